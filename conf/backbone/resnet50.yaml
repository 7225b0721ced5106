# torchvision ResNet50, layer4 (2048 ch) + 1x1 conv to 512
# weights: null / random = random init (seeded by init_seed), imagenet = torchvision / timm weights, a
# file, or a folder holding <name>.pth. Follows the top-level `weights=` switch unless set here.
_target_: vil.models.backbones.ResNet50
name: resnet50
weights: ${oc.select:weights,null}
freeze: true
init_seed: 0
