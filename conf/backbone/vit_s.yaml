# DINOv2 ViT-S/14 (timm) at 224x224 (inputs resized) + 3x3 s2 conv to 512, pooled 7x7
# weights: null / random = random init (seeded by init_seed), imagenet = torchvision / timm weights, a
# file, or a folder holding <name>.pth. Follows the top-level `weights=` switch unless set here.
_target_: vil.models.backbones.ViTS
name: vit_s
weights: ${oc.select:weights,null}
freeze: true
init_seed: 0
