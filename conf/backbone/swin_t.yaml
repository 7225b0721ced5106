# torchvision Swin-T, features before the final norm (768 ch) + 1x1 conv to 512
# weights: null / random = random init (seeded by init_seed), imagenet = torchvision / timm weights, a
# file, or a folder holding <name>.pth. Follows the top-level `weights=` switch unless set here.
_target_: vil.models.backbones.SwinT
name: swin_t
weights: ${oc.select:weights,null}
freeze: true
init_seed: 0
