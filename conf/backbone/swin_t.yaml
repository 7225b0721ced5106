# torchvision Swin-T, features before the final norm (768 ch) + 1x1 conv to 512
# weights: null = random init (seeded by init_seed), imagenet = torchvision / timm weights, or a file path.
name: swin_t
weights: null
freeze: true
init_seed: 0
