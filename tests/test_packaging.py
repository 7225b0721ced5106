"""A non-editable install works: the wheel carries `conf/` (as `vil.conf`) and every package of `vil/`,
and an installed copy composes the same configs and runs a Hydra entry point from them."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_the_package_list_names_every_package_of_the_source_tree():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    on_disk = {
        ".".join(p.parent.relative_to(ROOT).parts)
        for p in (ROOT / "vil").rglob("__init__.py")
        if "__pycache__" not in p.parts
    }
    assert listed == on_disk | {"vil.conf"}, (
        f"pyproject's [tool.setuptools] packages misses {sorted(on_disk - listed)} "
        f"or lists {sorted(listed - on_disk - {'vil.conf'})} that do not exist"
    )


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """The wheel built from a copy of the sources (the checkout is not written to), unpacked: what
    `pip install vil-*.whl` puts in site-packages."""
    src, out, site = (tmp_path_factory.mktemp(n) for n in ("src", "wheel", "site"))
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    for name in ("vil", "conf"):
        shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            str(src),
            "-w",
            str(out),
        ],
        check=True,
        capture_output=True,
    )
    (whl,) = out.glob("vil-*.whl")
    with zipfile.ZipFile(whl) as z:
        names = z.namelist()
        z.extractall(site)
    yaml_in_wheel = {n for n in names if n.startswith("vil/conf/") and n.endswith(".yaml")}
    yaml_in_tree = {
        f"vil/conf/{p.relative_to(ROOT / 'conf').as_posix()}" for p in (ROOT / "conf").rglob("*.yaml")
    }
    assert yaml_in_wheel == yaml_in_tree, (
        f"configs missing from the wheel: {sorted(yaml_in_tree - yaml_in_wheel)}"
    )
    return site


def _run(site: Path, cwd: Path, *args: str) -> str:
    env = {**os.environ, "PYTHONPATH": str(site), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    env.pop("VIL_ROOT", None)
    r = subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    return r.stdout


def test_an_installed_copy_composes_the_same_configs_from_its_own_conf(installed, tmp_path):
    from omegaconf import OmegaConf

    from vil.core.config import compose

    code = (
        "import vil, vil.core.config as c; from omegaconf import OmegaConf\n"
        "print(vil.__file__); print(c.CONF_DIR)\n"
        "print(OmegaConf.to_yaml(c.compose('train', ['experiment=vil_effnet_imagenet', 'task=insertion'])))"
    )
    out = _run(installed, tmp_path, "-c", code)
    module_file, conf_dir, composed = out.split("\n", 2)
    assert Path(module_file).is_relative_to(installed) and Path(conf_dir) == installed / "vil" / "conf"
    here = OmegaConf.to_yaml(compose("train", ["experiment=vil_effnet_imagenet", "task=insertion"]))
    assert composed.strip() == here.strip()


def test_an_installed_entry_point_reads_its_configs_from_the_package(installed, tmp_path):
    """`python -m vil.train --cfg job` (Hydra prints the composed job config and stops) from a folder
    with no conf/ in it: the entry point's config path is the installed copy."""
    out = _run(installed, tmp_path, "-m", "vil.train", "--cfg", "job", "experiment=act_all_swin", "seed=2")
    assert "experiment_name: act_all_swin" in out and "seed: 2" in out
    assert not (tmp_path / "conf").exists()
