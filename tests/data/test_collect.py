import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from vil.data.demos import run_collect
from vil.data.episode import EpisodeReader

ROOT = Path(__file__).resolve().parents[2]


def test_collect_writes_episodes_and_manifest(compose_cfg):
    cfg = compose_cfg("collect", "task=insertion", "data.num_episodes=2", "data.extra_cameras=[top]")
    m = run_collect(cfg)
    out = Path(cfg.data.dir)
    assert m["num_episodes"] == 2 and m["scripted_success_rate"] == 1.0
    assert m["mujoco_version"] and m["config"]["task"]["name"] == "insertion"
    with EpisodeReader(out / "episode_1.hdf5") as r:
        assert r.cameras == ["left", "top", "wrist", "wrist2"]
        assert r.images("left")[0].shape == (48, 64, 3)
        a = r.attrs
        assert a["seed"] == 1 and a["success"] and a["task"] == "insertion"
        assert a["cameras"]["left"]["path"]["base"]["position"] == pytest.approx([-0.2, 0.0, 0.6])
        assert a["spec"]["action"]["dim"] == 14
    # resume: nothing recomputed
    mtimes = {p.name: p.stat().st_mtime_ns for p in out.glob("episode_*.hdf5")}
    m2 = run_collect(cfg)
    assert m2["last_run"]["recorded"] == 0
    assert mtimes == {p.name: p.stat().st_mtime_ns for p in out.glob("episode_*.hdf5")}


def test_rerun_with_other_settings_is_refused(compose_cfg):
    run_collect(compose_cfg("collect", "data.num_episodes=1"))
    cfg = compose_cfg("collect", "data.num_episodes=1", "data.codec=lzf", "data.name=scripted_left_48x64")
    with pytest.raises(ValueError, match="holds a different dataset.*codec"):
        run_collect(cfg)


def _cli(tmp_path, *args, **kw):
    env = dict(os.environ, MUJOCO_GL="egl")
    return subprocess.Popen(
        [sys.executable, "-m", "vil.collect", f"paths.root_dir={tmp_path}", "preset=smoke", *args],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        start_new_session=True,
        **kw,
    )


def test_sigkill_then_rerun_completes_without_recomputing(tmp_path):
    args = ("data.num_episodes=3", "data.workers=1")
    p = _cli(tmp_path, *args)
    out = tmp_path / "data" / "transfer_cube" / "scripted_left_48x64"
    deadline = time.time() + 240
    while not (out / "episode_0.hdf5").exists():
        assert p.poll() is None and time.time() < deadline, p.stdout.read().decode()[-2000:]
        time.sleep(0.2)
    time.sleep(1.0)  # let it get into the middle of the next episode
    os.killpg(p.pid, signal.SIGKILL)
    p.wait()
    first = (out / "episode_0.hdf5").stat()
    done_before = sorted(x.name for x in out.glob("episode_*.hdf5"))
    assert len(done_before) < 3
    q = _cli(tmp_path, *args)
    log = q.communicate(timeout=300)[0].decode()
    assert q.returncode == 0, log[-2000:]
    assert (out / "episode_0.hdf5").stat().st_mtime_ns == first.st_mtime_ns  # not recomputed
    assert not list(out.glob("*.partial*"))
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["last_run"]["recorded"] == 3 - len(done_before)
    assert [e["seed"] for e in manifest["episodes"]] == [0, 1, 2]
    for i in range(3):
        with EpisodeReader(out / f"episode_{i}.hdf5") as r:
            assert len(r) == 400


@pytest.mark.parametrize(
    "override, valid",
    [("task=pick_place", "transfer_cube"), ("viewpoint=sideways", "symmetric"), ("preset=huge", "quick")],
)
def test_cli_unknown_option_names_valid_ones(tmp_path, override, valid):
    p = _cli(tmp_path, override)
    log = p.communicate(timeout=120)[0].decode()
    assert p.returncode != 0
    assert override.split("=")[1] in log and valid in log


def test_cli_invisible_viewpoint_fails_before_recording(tmp_path):
    p = _cli(tmp_path, "viewpoint=parametric", "viewpoint.elevation=-30")
    log = p.communicate(timeout=120)[0].decode()
    assert p.returncode != 0 and "under the table top" in log
    assert not list((tmp_path / "data").rglob("episode_*.hdf5"))


def test_parallel_workers_give_identical_episodes(compose_cfg):
    one = compose_cfg("collect", "data.num_episodes=2", "data.workers=1", "data.name=w1")
    two = compose_cfg("collect", "data.num_episodes=2", "data.workers=2", "data.name=w2")
    run_collect(one)
    run_collect(two)
    for i in range(2):
        with (
            EpisodeReader(Path(one.data.dir) / f"episode_{i}.hdf5") as a,
            EpisodeReader(Path(two.data.dir) / f"episode_{i}.hdf5") as b,
        ):
            np.testing.assert_array_equal(a.action, b.action)
            np.testing.assert_array_equal(a.images("left")[200], b.images("left")[200])


def test_killed_parent_takes_its_collection_workers_at_once(tmp_path):
    """SIGKILL to `vil.collect` alone (not its process group): its pool workers end within half a second (without PR_SET_PDEATHSIG they finish their episode first)."""
    import psutil

    # 240x320 frames: an episode takes seconds, so a worker is mid-episode when the parent dies
    p = _cli(tmp_path, "data.num_episodes=6", "data.workers=2", "data.height=240", "data.width=320")
    out = tmp_path / "data" / "transfer_cube" / "scripted_left_240x320"
    deadline = time.time() + 240
    parent = psutil.Process(p.pid)
    while not (out / "episode_0.hdf5").exists() or len(parent.children()) < 2:
        assert p.poll() is None and time.time() < deadline, p.stdout.read().decode()[-2000:]
        time.sleep(0.2)
    workers = parent.children(recursive=True)
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    gone, alive = psutil.wait_procs(workers, timeout=0.5)
    alive = [w for w in alive if _running(w)]  # a zombie has ended (nobody may reap it in a container)
    for w in alive:  # do not leave them behind if the test fails
        w.kill()
    assert not alive, f"{len(alive)} of {len(workers)} workers outlived their killed parent"


def _running(proc) -> bool:
    import psutil

    try:
        return proc.status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False
