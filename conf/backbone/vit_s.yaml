# DINOv2 ViT-S/14 (timm) at 224x224 (inputs resized) + 3x3 s2 conv to 512, pooled 7x7
# weights: null = random init (seeded by init_seed), imagenet = torchvision / timm weights, or a file path.
name: vit_s
weights: null
freeze: true
init_seed: 0
