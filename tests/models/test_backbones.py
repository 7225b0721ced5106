import pytest
import torch
from omegaconf import OmegaConf

from vil.core.config import CONF_DIR, group_options
from vil.models.backbones import Backbone, build_backbone, instantiate_backbone


def _cfg(name):
    # as composed under a root whose `weights` switch is unset (the default)
    root = OmegaConf.create({"weights": None, "bb": OmegaConf.load(CONF_DIR / "backbone" / f"{name}.yaml")})
    return OmegaConf.to_container(root.bb, resolve=True)


@pytest.mark.parametrize("name", group_options("backbone"))
def test_every_option_names_its_class_with_target(name):
    """`_target_` is the class Hydra instantiates; the option's `name` is that class's name."""
    from hydra.utils import get_class

    cls = get_class(_cfg(name)["_target_"])
    assert issubclass(cls, Backbone) and cls.name == name


def test_a_target_that_builds_another_backbone_is_refused():
    c = {**_cfg("resnet18"), "_target_": "vil.models.backbones.ResNet50"}
    with pytest.raises(ValueError, match="_target_='vil.models.backbones.ResNet50' builds 'resnet50'"):
        instantiate_backbone(c)
    with pytest.raises(ValueError, match="is not a vil.models.backbones.Backbone"):
        instantiate_backbone({**_cfg("resnet18"), "_target_": "torch.nn.Linear"})


def test_a_config_saved_before_target_existed_builds_the_same_backbone():
    """Run folders written before conf/backbone/ named classes: the option of their `name` does."""
    c = _cfg("resnet18")
    old = {k: v for k, v in c.items() if k != "_target_"}
    a, b = instantiate_backbone(c), instantiate_backbone(old)
    assert type(a) is type(b) and all(
        torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values(), strict=True)
    )


@pytest.mark.parametrize("name", group_options("backbone"))
def test_backbone_contract(name):
    bb = instantiate_backbone(_cfg(name))  # the option as composed, built by Hydra's instantiate
    x = torch.rand(2, 3, 48, 64)
    y = bb(x)
    assert y.shape[:2] == (2, 512) and y.ndim == 4
    assert bb.trunk_forward(x).shape[1] == bb.trunk_channels
    assert all(not p.requires_grad for p in bb.trunk.parameters())  # frozen by default
    adapter = list(bb.adapter.parameters())
    assert all(p.requires_grad for p in adapter)
    assert (len(adapter) == 0) == (name == "resnet18")  # ResNet18 already gives 512 channels
    y.sum().backward() if adapter else None
    expected_hw = {"vit_s": (7, 7)}.get(name, (2, 2))
    assert tuple(y.shape[-2:]) == expected_hw


@pytest.mark.parametrize("name", ["resnet18", "swin_t"])
def test_trainable_backbone_gets_gradients(name):
    bb = build_backbone(name, freeze=False)
    bb(torch.rand(1, 3, 48, 64)).sum().backward()
    grads = [p.grad for p in bb.trunk.parameters() if p.requires_grad]
    assert grads and all(g is not None for g in grads[-3:])


def test_init_seed_is_independent_of_the_global_seed():
    torch.manual_seed(1)
    a = build_backbone("resnet18", init_seed=7)
    torch.manual_seed(2)
    b = build_backbone("resnet18", init_seed=7)
    c = build_backbone("resnet18", init_seed=8)
    pa, pb, pc = (next(m.trunk.parameters()) for m in (a, b, c))
    assert torch.equal(pa, pb) and not torch.equal(pa, pc)
    # building a backbone leaves the training RNG stream untouched
    torch.manual_seed(3)
    ref = torch.rand(3)
    torch.manual_seed(3)
    build_backbone("resnet18", init_seed=9)
    assert torch.equal(torch.rand(3), ref)


def test_weights_from_a_local_file(tmp_path):
    import torchvision

    net = torchvision.models.resnet18(weights=None)
    torch.nn.init.constant_(net.conv1.weight, 0.123)
    f = tmp_path / "r18.pth"
    torch.save(net.state_dict(), f)
    bb = build_backbone("resnet18", weights=str(f))
    assert torch.allclose(bb.trunk[0].weight, torch.full_like(bb.trunk[0].weight, 0.123))
    with pytest.raises(FileNotFoundError, match="does not exist"):
        build_backbone("resnet18", weights=str(tmp_path / "missing.pth"))


def test_weights_from_a_folder_pick_each_backbones_file(tmp_path):
    """`weights=<folder>`: every backbone loads <folder>/<its name>.pth (or .safetensors)."""
    import torchvision
    from safetensors.torch import save_file

    net = torchvision.models.resnet18(weights=None)
    torch.nn.init.constant_(net.conv1.weight, 0.25)
    save_file({k: v.contiguous() for k, v in net.state_dict().items()}, tmp_path / "resnet18.safetensors")
    bb = build_backbone("resnet18", weights=str(tmp_path))
    assert torch.equal(bb.trunk[0].weight, torch.full_like(bb.trunk[0].weight, 0.25))
    assert bb.weights == str(tmp_path / "resnet18.safetensors")  # what the feature cache key records
    with pytest.raises(
        FileNotFoundError, match=r"has no resnet50\{.pth,.pt,.safetensors\}; it holds \['resnet18"
    ):
        build_backbone("resnet50", weights=str(tmp_path))


def test_unknown_backbone_names_valid_ones():
    valid = "'effnet_lite0', 'effnet_lite1', 'effnet_lite2', 'resnet18', 'resnet50', 'swin_t', 'vit_s'"
    with pytest.raises(
        ValueError, match=f"unknown backbone 'efficientnet'; valid backbone options: \\[{valid}\\]"
    ):
        build_backbone("efficientnet")


def test_centre_crop_keeps_the_centre_and_never_upsamples():
    from vil.models.backbones import centre_crop

    x = torch.arange(96 * 128, dtype=torch.float32).view(1, 1, 96, 128).expand(1, 3, 96, 128)
    small = centre_crop(x, (224, 224))  # 96x128 → central 96x96, not blown up to 224
    assert small.shape[-2:] == (96, 96)
    assert torch.equal(small, x[..., :, 16:112])
    big = centre_crop(torch.rand(2, 3, 480, 640), (224, 224))  # 480x640 → 480x480 → 224x224
    assert big.shape == (2, 3, 224, 224)
    bb = build_backbone("resnet18", crop=(224, 224))
    assert bb(torch.rand(1, 3, 96, 128)).shape[-2:] == (3, 3)  # 96x96 through stride 32
    with pytest.raises(ValueError, match="crop"):
        build_backbone("resnet18", crop=(0, 224))
