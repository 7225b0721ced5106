"""Bad inputs through the real CLI (issue 28): each exits non-zero, prints an error naming what is wrong
(key, value and valid range, or file and field), and leaves the data and run folders byte-identical."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.data.test_integrity import DATASET, copy_smoke_root, plant_nan

REPO = Path(__file__).resolve().parent.parent


def tree_hash(root: Path) -> dict[str, str]:
    """relative path -> sha256 of every file under `root`."""
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


# (id, entry, setup, overrides, strings the printed error must contain)
CASES = [
    (
        "nan-action",
        "train",
        "nan",
        [],
        [
            "episode_1.hdf5",
            "/action holds 1 non-finite",
            "/action[3, 2] = nan",
            "loader.skip_bad_episodes=true",
        ],
    ),
    (
        "num-episodes-minus-1",
        "collect",
        None,
        ["data.num_episodes=-1"],
        ["data.num_episodes=-1 is out of range", "an integer >= 1"],
    ),
    (
        "num-episodes-0",
        "collect",
        None,
        ["data.num_episodes=0"],
        ["data.num_episodes=0 is out of range", "an integer >= 1"],
    ),
    (
        "manifest-shrink",
        "collect",
        None,
        ["data.num_episodes=1"],
        ["holds 2 episodes", "data.num_episodes=1", "data.shrink=true"],
    ),
    (
        "camera-twice",
        "train",
        None,
        ["experiment=vil", "task.egocentric=[wrist,left]"],
        [
            "task.egocentric=['wrist', 'left']",
            "the cameras would be ['wrist', 'left', 'left']",
            "viewpoint.name",
        ],
    ),
    (
        "typo-plus-key",
        "train",
        None,
        ["+trainer.max_step=5"],
        [
            "unknown config key 'trainer.max_step'",
            "'+trainer.max_step=5'",
            "did you mean 'trainer.max_steps'",
        ],
    ),
    (
        "moved-key",
        "train",
        None,
        ["+data.train_split=0.5"],
        ["unknown config key 'data.train_split'", "it is 'loader.train_split' now"],
    ),
    (
        "train-split-range",
        "train",
        None,
        ["loader.train_split=1.5"],
        ["loader.train_split=1.5 is out of range", "a number in (0, 1]"],
    ),
    (
        "garbage-weights-file",
        "train",
        "garbage",
        ["experiment=vil", "encoder.egocentric.weights={root}/garbage.pth"],
        [
            "encoder.egocentric.weights=",
            "backbone 'resnet18'",
            "garbage.pth is not a state dict",
            ".safetensors",
        ],
    ),
    (
        "pickle-payload-weights-file",
        "train",
        "payload",
        ["experiment=vil", "encoder.egocentric.weights={root}/payload.pth"],
        ["encoder.egocentric.weights=", "payload.pth is not a state dict", "no pickled code"],
    ),
    (
        "batch-size-range",
        "train",
        None,
        ["trainer.batch_size=0"],
        ["trainer.batch_size=0 is out of range", "an integer >= 1"],
    ),
]


@pytest.mark.parametrize(
    "entry, setup, overrides, expected", [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_bad_input_fails_clearly_and_changes_nothing(
    smoke_data_root, tmp_path, entry, setup, overrides, expected
):
    root = copy_smoke_root(smoke_data_root, tmp_path / "root")
    if setup == "nan":
        plant_nan(root / DATASET / "episode_1.hdf5")
    elif setup == "garbage":
        (root / "garbage.pth").write_bytes(os.urandom(4096))
    elif setup == "payload":  # a pickle that would write a file when unpickled
        import pickle

        class Payload:
            def __reduce__(self):
                return (Path.write_text, (tmp_path / "PWNED", "code ran"))

        (root / "payload.pth").write_bytes(pickle.dumps({"conv1.weight": Payload()}))
    overrides = [o.replace("{root}", str(root)) for o in overrides]
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "notes.txt").write_text("a run folder that must survive\n")
    args = [f"paths.root_dir={root}", f"paths.output_dir={tmp_path / 'out'}", "preset=smoke", *overrides]
    if entry == "train":
        args += [f"run_dir={run_dir}", "threads=1", "trainer.accelerator=cpu"]
    data_before, run_before = tree_hash(root), tree_hash(run_dir)
    p = subprocess.run(
        [sys.executable, "-m", f"vil.{entry}", *args],
        cwd=REPO,
        env=dict(os.environ, MUJOCO_GL="egl", PYOPENGL_PLATFORM="egl"),
        capture_output=True,
        text=True,
        timeout=240,
    )
    out = p.stdout + p.stderr
    assert p.returncode != 0, out
    for s in expected:
        assert s in out, f"{s!r} not in:\n{out}"
    assert not (tmp_path / "PWNED").exists()  # no code from a file ran
    data_after, run_after = tree_hash(root), tree_hash(run_dir)
    assert data_after == data_before  # the dataset: nothing lost, changed or added
    assert {k: run_after.get(k) for k in run_before} == run_before  # the run folder: nothing lost or changed
    if os.environ.get("VIL_BAD_INPUT_REPORT"):  # the closing note's table: python -m tests.bad_input_table
        import json

        all_lines = out.splitlines()
        at = [i for i, ln in enumerate(all_lines) if "Error" in ln and "HYDRA_FULL_ERROR" not in ln]
        err = all_lines[at[-1]] if at else all_lines[-1]
        if at and err.endswith(":") and at[-1] + 1 < len(all_lines):  # ConfigError: the problems follow
            err += " " + all_lines[at[-1] + 1].strip()
        kept = {k: run_after.get(k) for k in run_before}  # the files that were there (Hydra adds its log)
        rec = {"command": f"python -m vil.{entry} " + " ".join(o.replace(str(root), "<root>") for o in overrides),
               "rc": p.returncode, "error": err.replace(str(root), "<root>"),
               "data_hash": _digest(data_before), "data_hash_after": _digest(data_after),
               "run_hash": _digest(run_before), "run_hash_after": _digest(kept),
               "run_added": sorted(set(run_after) - set(run_before))}  # fmt: skip
        with open(os.environ["VIL_BAD_INPUT_REPORT"], "a") as f:
            f.write(json.dumps(rec) + "\n")


def _digest(tree: dict[str, str]) -> str:
    return hashlib.sha256("".join(f"{k}:{v}" for k, v in sorted(tree.items())).encode()).hexdigest()[:12]
