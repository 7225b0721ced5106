# torchvision ResNet18, layer4 (512 ch, stride 32), frozen batch-norm
# weights: null / random = random init (seeded by init_seed), imagenet = torchvision / timm weights, a
# file, or a folder holding <name>.pth. Follows the top-level `weights=` switch unless set here.
_target_: vil.models.backbones.ResNet18
name: resnet18
weights: ${oc.select:weights,null}
freeze: true
init_seed: 0
