# torchvision ResNet18, layer4 (512 ch, stride 32), frozen batch-norm
# weights: null = random init (seeded by init_seed), imagenet = torchvision / timm weights, or a file path.
name: resnet18
weights: null
freeze: true
init_seed: 0
