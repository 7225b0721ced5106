# torchvision ResNet50, layer4 (2048 ch) + 1x1 conv to 512
# weights: null = random init (seeded by init_seed), imagenet = torchvision / timm weights, or a file path.
name: resnet50
weights: null
freeze: true
init_seed: 0
