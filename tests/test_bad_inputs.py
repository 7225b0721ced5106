"""Bad inputs through the real CLI (issue 28): each prints one line on stderr, `error: ` and what is
wrong (key, value and valid range, or file and field) and what to do, exits with status 2 without a
traceback (vil.core.errors), and leaves the data and run folders byte-identical. An unexpected error keeps
its traceback and status 1; verbose mode shows an expected error's traceback too."""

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
    (
        "truncated-manifest",
        "train",
        "truncate-manifest",
        [],
        ["truncated or corrupt JSON file", f"{DATASET}/manifest.json", "python -m vil.collect"],
    ),
    (
        "truncated-policy",
        "eval",
        "truncate-policy",
        [],
        ["truncated or corrupt torch file", "run/policy.pt", "delete the policy.pt", "python -m vil.train"],
    ),
    (
        "malformed-lerobot-info",
        "export",
        "lerobot-info",
        ["format=vil", "format.source={root}/lerobot_in", "data=lerobot"],
        ["truncated or corrupt JSON file", "lerobot_in/meta/info.json", "LeRobotDataset again"],
    ),
    (
        "override-unknown-key",  # Hydra's composition error, no `+`
        "train",
        None,
        ["trainer.max_step=5"],
        ["unknown config key 'trainer.max_step'", "did you mean 'trainer.max_steps'", "'max_steps'"],
    ),
    (
        "group-option-typo",  # Hydra's composition error
        "train",
        None,
        ["viewpoint=nvel"],
        ["config group 'viewpoint' has no option 'nvel'", "did you mean viewpoint=novel", "'symmetric'"],
    ),
]


@pytest.mark.parametrize(
    "entry, setup, overrides, expected", [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_bad_input_fails_clearly_and_changes_nothing(
    smoke_data_root, tmp_path, entry, setup, overrides, expected
):
    root = copy_smoke_root(smoke_data_root, tmp_path / "root")
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "notes.txt").write_text("a run folder that must survive\n")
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
    elif setup == "truncate-manifest":  # a copy cut short
        m = root / DATASET / "manifest.json"
        m.write_bytes(m.read_bytes()[:100])
    elif setup == "truncate-policy":  # a run folder whose policy.pt was copied half
        import torch

        torch.save(
            {"config": {}, "state_dict": {"w": torch.zeros(4096)}, "normalizer": {}}, run_dir / "policy.pt"
        )
        blob = (run_dir / "policy.pt").read_bytes()
        (run_dir / "policy.pt").write_bytes(blob[: len(blob) // 2])
    elif setup == "lerobot-info":  # a LeRobotDataset whose meta/info.json is cut short
        (root / "lerobot_in" / "meta").mkdir(parents=True)
        (root / "lerobot_in" / "meta" / "info.json").write_text('{"codebase_version": "v3.0", "fps": ')
    overrides = [o.replace("{root}", str(root)) for o in overrides]
    args = [f"paths.root_dir={root}", f"paths.output_dir={tmp_path / 'out'}", *overrides]
    if entry in ("train", "eval"):
        args += [f"run_dir={run_dir}", "threads=1"]
    if entry != "eval":  # eval's config has no preset: the run folder says the scale
        args += ["preset=smoke"]
    if entry == "train":
        args += ["trainer.accelerator=cpu"]
    data_before, run_before = tree_hash(root), tree_hash(run_dir)
    p = subprocess.run(  # VIL_DEBUG="": no tracebacks asked for, whatever the caller's environment
        [sys.executable, "-m", f"vil.{entry}", *args],
        cwd=REPO,
        env=dict(os.environ, MUJOCO_GL="egl", PYOPENGL_PLATFORM="egl", VIL_DEBUG=""),
        capture_output=True,
        text=True,
        timeout=240,
    )
    out = p.stdout + p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: "), out
    assert "Traceback" not in out and "HYDRA_FULL_ERROR" not in out, out
    for s in expected:
        assert s in lines[0], f"{s!r} not in:\n{lines[0]}"
    assert not (tmp_path / "PWNED").exists()  # no code from a file ran
    data_after, run_after = tree_hash(root), tree_hash(run_dir)
    assert data_after == data_before  # the dataset: nothing lost, changed or added
    assert {k: run_after.get(k) for k in run_before} == run_before  # the run folder: nothing lost or changed
    if os.environ.get("VIL_BAD_INPUT_REPORT"):  # the bad-input table: one JSON line per case
        import json

        kept = {k: run_after.get(k) for k in run_before}  # the files that were there (Hydra adds its log)
        rec = {"command": f"python -m vil.{entry} " + " ".join(o.replace(str(root), "<root>") for o in overrides),
               "rc": p.returncode, "error": lines[0].replace(str(root), "<root>").replace(str(tmp_path), "<tmp>"),
               "data_hash": _digest(data_before), "data_hash_after": _digest(data_after),
               "run_hash": _digest(run_before), "run_hash_after": _digest(kept),
               "run_added": sorted(set(run_after) - set(run_before))}  # fmt: skip
        with open(os.environ["VIL_BAD_INPUT_REPORT"], "a") as f:
            f.write(json.dumps(rec) + "\n")


def _digest(tree: dict[str, str]) -> str:
    return hashlib.sha256("".join(f"{k}:{v}" for k, v in sorted(tree.items())).encode()).hexdigest()[:12]


def _run(args: list[str], **env: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, *args], cwd=REPO, env=dict(os.environ, MUJOCO_GL="egl", VIL_DEBUG="", **env),
        capture_output=True, text=True, timeout=240,
    )  # fmt: skip


def test_an_unexpected_error_keeps_its_traceback_and_status_1(tmp_path):
    """A bug, not the user's: Python's traceback (through the real Hydra entry point) and status 1."""
    boom = "import vil.cli.collect as c; c.run_collect = lambda cfg: {}['no such key']; c.main()"
    p = _run(["-c", boom, f"paths.output_dir={tmp_path}"])
    assert p.returncode == 1, p.stderr
    assert "Traceback (most recent call last)" in p.stderr and "KeyError: 'no such key'" in p.stderr, p.stderr
    assert not any(ln.startswith("error: ") for ln in p.stderr.splitlines()), p.stderr


def test_verbose_shows_an_expected_errors_traceback(tmp_path, capsys, monkeypatch):
    """`verbose=true` on a Hydra entry point's command line, `VIL_DEBUG=1` anywhere (an argparse main
    here): the traceback, then the same one line, still status 2."""
    p = _run(["-m", "vil.collect", "data.num_episodes=0", "verbose=true", f"paths.output_dir={tmp_path}"])
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode == 2 and "Traceback (most recent call last)" in p.stderr, p.stderr
    assert lines[-1].startswith("error: ") and "data.num_episodes=0 is out of range" in lines[-1], p.stderr

    from vil.core.errors import ConfigError, cli

    @cli
    def main(argv=None):
        raise ConfigError("x=3 is out of range: valid values are an integer <= 2")

    for debug, traced in (("0", False), ("1", True)):
        monkeypatch.setenv("VIL_DEBUG", debug)
        with pytest.raises(SystemExit) as e:
            main([])
        err = capsys.readouterr().err
        assert e.value.code == 2 and ("Traceback" in err) is traced, err
        assert err.splitlines()[-1] == "error: x=3 is out of range: valid values are an integer <= 2"
