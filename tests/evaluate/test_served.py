"""A policy served from another environment (vil.evaluate.served, vil/evaluate/policy_server.py) under
vil's evaluator: the wire protocol, the real server as a subprocess (its `replay` and `zero` policies
need no lerobot) running episodes through `python -m vil.eval`'s function, the metrics files it
writes, and the errors of a server that dies, stalls, or takes other inputs than the world has.
The LeRobot path itself (a LeRobot ACT trained for a few steps, served from .venv-lerobot) is the
slow test at the end."""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import compose_config
from vil.core.io import atomic_write_json
from vil.data.demos import ACTION_SPEC
from vil.data.episode import write_episode
from vil.evaluate import policy_server as wire
from vil.evaluate.served import ServerError, serve_policy, served_world
from vil.sim.constants import START_ARM_POSE
from vil.sim.viewpoints import load_viewpoint

ROOT = Path(__file__).resolve().parents[2]
HW = (24, 32)
STEPS = 6
LEROBOT_PY = ROOT / ".venv-lerobot" / "bin" / "python"


@pytest.fixture(scope="module")
def export(tmp_path_factory) -> Path:
    """A vil dataset of one short episode (dataset.json as vil.collect writes it) exported as a
    LeRobotDataset by vil.data.lerobot: what a served policy's world is read from."""
    import yaml

    from vil.data.lerobot import export_lerobot

    root = tmp_path_factory.mktemp("served")
    src, T = root / "vil", 4
    same = load_viewpoint("same")
    attrs = {"sim": True, "task": "transfer_cube", "episode_index": 0, "seed": 0, "success": True,
             "max_reward": 4, "cameras": {"wrist": {"name": "wrist"}, "left": same}, "height": HW[0],
             "width": HW[1], "dt": 0.02, "spec": {"action": ACTION_SPEC, "qpos": ACTION_SPEC}}  # fmt: skip
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 255, (T, *HW, 3), dtype=np.uint8)
    write_episode(src / "episode_0.hdf5", qpos=np.tile(START_ARM_POSE[:14], (T, 1)), qvel=np.zeros((T, 14)),
                  action=np.tile(START_ARM_POSE[:14], (T, 1)), images={"wrist": frames, "left": frames},
                  env_state=np.zeros((T, 7)), reward=np.zeros(T, np.int8), attrs=attrs)  # fmt: skip
    atomic_write_json(src / "manifest.json", {"task": "transfer_cube", "num_episodes": 1, "action_spec": ACTION_SPEC,
                      "episodes": [{"index": 0, "seed": 0, "success": True, "max_reward": 4, "file": "episode_0.hdf5"}]})  # fmt: skip
    atomic_write_json(src / "dataset.json", {"task": "transfer_cube", "cameras": ["wrist", "left"],
                      "viewpoints": {"left": same}, "height": HW[0], "width": HW[1], "shadows": False,
                      "multisample": 4, "codec": "gzip"})  # fmt: skip
    video = yaml.safe_load((ROOT / "conf" / "video" / "lossless.yaml").read_text())
    out = root / "lerobot"
    export_lerobot(src, out, repo_id="vil/served_test", video=video, egocentric=["wrist"], progress=False)
    return out


@pytest.fixture(scope="module")
def actions(tmp_path_factory) -> Path:
    """STEPS distinct joint targets near the start pose (float64: the bridge must carry them exactly)."""
    a = np.tile(START_ARM_POSE[:14], (STEPS, 1)) + 0.01 * np.arange(STEPS)[:, None] * np.linspace(-1, 1, 14)
    path = tmp_path_factory.mktemp("actions") / "actions.npy"
    np.save(path, a)
    return path


def _cfg(tmp_path: Path, *overrides: str):
    return compose_config("eval", [f"paths.root_dir={tmp_path}", f"policy_server.python={sys.executable}",
                                   "n_trials=2", f"max_steps={STEPS}", "videos=0", "progress=false",
                                   "threads=1", *overrides])  # fmt: skip


def _ps(export: Path, **kw):
    cfg = {"policy": "zero", "checkpoint": None, "python": sys.executable, "dataset": str(export), "cameras": None,
           "device": "cpu", "start_timeout": 60, "step_timeout": 30, **kw}  # fmt: skip
    return cfg


# ----------------------------------------------------------------------------------------- protocol
def test_messages_round_trip_exactly_and_only_plain_dtypes_cross():
    arrays = {
        "observation.state": np.linspace(0, 1, 14),
        "observation.images.left": np.arange(24, dtype=np.uint8).reshape(2, 4, 3),
    }
    blob = wire.encode({"op": "act", "task": "cube"}, arrays)
    pos = 0

    def read(n):
        nonlocal pos
        pos += n
        return blob[pos - n : pos]

    header, back = wire.decode(read)
    assert header == {"op": "act", "task": "cube"} and pos == len(blob)
    for k, a in arrays.items():
        assert back[k].dtype == a.dtype and np.array_equal(back[k], a) and back[k].flags.writeable
    with pytest.raises(wire.ProtocolError, match="dtype object"):
        wire.encode({"op": "act"}, {"x": np.array([None])})
    with pytest.raises(wire.ProtocolError, match="not a policy-server message"):
        wire.decode(lambda n: b"PICKLE\x00\x00"[:n])


def _requests(*messages) -> io.BytesIO:
    return io.BytesIO(b"".join(wire.encode(h, a) for h, a in messages))


def _replies(out) -> list:
    stream, got = io.BytesIO(out.getvalue()), []
    while (m := wire.read_message(stream)) is not None:
        got.append(m)
    return got


def test_the_server_loop_answers_each_request_and_survives_a_bad_one(export, actions):
    """serve() in this process on in-memory streams: ready first, a replayed episode from its first row
    after every reset, an error reply naming the fault for a wrong observation or an unknown op, and the
    loop still serving after it; `close` ends it with `bye` although requests follow."""
    policy = wire.build_policy(argparse_ns(policy="replay", dataset=str(export), actions=str(actions)))
    feats = policy.features
    obs = {
        wire.STATE: np.zeros(14),
        **{k: np.zeros((h, w, 3), np.uint8) for k, (_, h, w) in feats["images"].items()},
    }
    a = np.load(actions)
    inp = _requests(({"op": "reset", "seed": 3}, None), ({"op": "act", "task": "cube"}, obs),
                    ({"op": "act"}, obs), ({"op": "act"}, {wire.STATE: np.zeros(14)}), ({"op": "jump"}, None),
                    ({"op": "reset", "seed": 4}, None), ({"op": "act"}, obs), ({"op": "close"}, None),
                    ({"op": "reset", "seed": 5}, None))  # fmt: skip
    out = io.BytesIO()
    wire.serve(policy, inp, out)
    got = _replies(out)
    ops = [h["op"] for h, _ in got]
    assert ops == ["ready", "ok", "action", "action", "error", "error", "ok", "action", "bye"]
    ready = got[0][0]
    assert (
        ready["protocol"] == wire.PROTOCOL
        and ready["inputs"] == feats
        and ready["identity"]["type"] == "replay"
    )
    assert ready["identity"]["actions_digest"] == hashlib.sha256(actions.read_bytes()).hexdigest()[:16]
    acts = [arr[wire.ACTION] for h, arr in got if h["op"] == "action"]
    assert np.array_equal(acts[0], a[0]) and np.array_equal(acts[1], a[1]) and np.array_equal(acts[2], a[0])
    assert acts[0].dtype == np.float64  # exactly the recorded targets
    assert "KeyError" in got[4][0]["error"] and "the policy takes" in got[4][0]["error"]
    assert "unknown request 'jump'" in got[5][0]["error"] and "Traceback" in got[5][0]["traceback"]
    # EOF before a message is a clean end; EOF inside one is an error that says where
    out2 = io.BytesIO()
    wire.serve(wire.ZeroPolicy(export), _requests(({"op": "act"}, obs)), out2)
    (h0, _), (h1, arr1) = _replies(out2)
    assert h0["identity"] == {"type": "zero", "dataset": str(export)} and np.array_equal(
        arr1[wire.ACTION], np.zeros(14)
    )
    cut = io.BytesIO(wire.encode({"op": "act"}, obs)[:-5])
    with pytest.raises(EOFError, match="inside a message"):
        wire.read_message(cut)


def argparse_ns(**kw):
    return argparse.Namespace(**{"policy": "zero", "checkpoint": None, "dataset": None, "actions": None,
                                 "device": "cpu", **kw})  # fmt: skip


@pytest.mark.parametrize(
    "kw, error, match",
    [
        ({"policy": "lerobot"}, ValueError, "needs --checkpoint"),
        ({"policy": "zero"}, ValueError, "needs --dataset"),
        ({"policy": "replay", "dataset": "EXPORT"}, ValueError, "needs --actions"),
        ({"policy": "zero", "dataset": "/no/such/dataset"}, FileNotFoundError, "not a LeRobotDataset folder"),
        (
            {"policy": "replay", "dataset": "EXPORT", "actions": "BAD"},
            ValueError,
            r"shape \(3, 5\); want \(T, 14\)",
        ),
    ],
)
def test_a_server_built_from_bad_arguments_names_what_is_missing(export, tmp_path, kw, error, match):
    bad = tmp_path / "bad.npy"
    np.save(bad, np.zeros((3, 5)))
    kw = {k: {"EXPORT": str(export), "BAD": str(bad)}.get(v, v) for k, v in kw.items()}
    with pytest.raises(error, match=match):
        wire.build_policy(argparse_ns(**kw))


def test_a_checkpoints_identity_holds_its_digests_step_and_training_dataset(tmp_path):
    """What a served LeRobot checkpoint is known by (skip-if-done keys on it): the digests of its config
    and weights, the step from its checkpoints/<step>/pretrained_model path, and train_config.json's
    dataset and seed; a retrained checkpoint (other weights) gets another identity."""
    ck = tmp_path / "checkpoints" / "003000" / "pretrained_model"
    ck.mkdir(parents=True)
    (ck / "config.json").write_text('{"type": "act"}')
    (ck / "model.safetensors").write_bytes(b"weights-1")
    (ck / "train_config.json").write_text(
        json.dumps({"dataset": {"root": "/d", "repo_id": "vil/x"}, "seed": 7, "steps": 3000})
    )
    (tmp_path / "checkpoints" / "last").symlink_to("003000")
    ident = wire._checkpoint_identity(tmp_path / "checkpoints" / "last" / "pretrained_model")
    assert ident["step"] == 3000 and ident["dataset"] == "/d" and ident["repo_id"] == "vil/x"
    assert ident["train_seed"] == 7 and ident["train_steps"] == 3000
    assert ident["config_digest"] == hashlib.sha256(b'{"type": "act"}').hexdigest()[:16]
    (ck / "model.safetensors").write_bytes(b"weights-2")
    assert wire._checkpoint_identity(ck)["weights_digest"] != ident["weights_digest"]
    other = tmp_path / "elsewhere"
    other.mkdir()
    (other / "config.json").write_text("{}")
    assert (
        wire._checkpoint_identity(other)["step"] is None
        and wire._checkpoint_identity(other)["weights_digest"] is None
    )


# ------------------------------------------------------------------------------ through the evaluator
def test_a_replayed_policy_runs_every_condition_and_writes_vils_metrics(tmp_path, export, actions):
    from vil.evaluate.evaluator import served_dir
    from vil.evaluate.job import run_eval

    cfg = _cfg(tmp_path, "policy_server.policy=replay", f"policy_server.checkpoint={actions}",
               f"policy_server.dataset={export}", "policy_server.name=replay", "viewpoints=[same,symmetric]")  # fmt: skip
    res = run_eval(cfg)
    folder = served_dir(tmp_path / "outputs", "replay") / "eval"
    want = hashlib.sha256(np.load(actions).astype(np.float64).tobytes()).hexdigest()[:16]
    for view, camera in (("same", "left"), ("symmetric", "right")):
        m = json.loads((folder / view / "metrics.json").read_text())
        assert m == json.loads(json.dumps(res[view]))
        for key in ("n", "successes", "success_rate", "wilson95", "stage_rates", "episodes", "protocol",
                    "viewpoint_path", "provenance", "condition", "task", "experiment"):  # fmt: skip
            assert key in m, key
        assert m["n"] == 2 and m["task"] == "transfer_cube" and m["experiment"] == "replay"
        assert [e["seed"] for e in m["episodes"]] == [1000, 1001] and m["protocol"]["seeds"] == [1000, 1001]
        assert m["protocol"]["query_every"] == 1 and m["slot_to_camera"] == {"wrist": "wrist", "left": camera}
        # asked every step, and every executed action is the served one to the last bit
        assert all(e["queries"] == STEPS and e["action_digest"] == want for e in m["episodes"])
        ident = m["served"]["identity"]
        assert (
            ident["type"] == "replay"
            and len(ident["actions_digest"]) == 16
            and m["checkpoint"] == str(actions)
        )
    assert (folder / "policy_server.log").is_file()
    again = run_eval(cfg)  # the same policy and protocol: found done
    assert again["same"]["wall_seconds"] == res["same"]["wall_seconds"]


def test_the_served_world_comes_from_the_export(export):
    from vil.data.lerobot import LeRobotFolder

    info = LeRobotFolder.open(export).info
    inputs = wire.dataset_features(export)
    world, keys, exo = served_world(info, inputs, None, "zero", {"type": "zero"})
    assert keys == {"wrist": "observation.images.wrist", "left": "observation.images.left"} and exo == "left"
    assert world["task"]["name"] == "transfer_cube" and world["viewpoint"]["name"] == "left"
    assert (world["data"]["height"], world["data"]["width"]) == HW and world["policy"]["query_every"] == 1
    with pytest.raises(
        ValueError,
        match=r"no camera is mapped to 'observation.images.left'.*valid vil cameras: \['wrist', 'left'\]",
    ):
        served_world(
            info, inputs, {"left": "observation.images.top", "wrist": "observation.images.wrist"}, "z", {}
        )
    with pytest.raises(ValueError, match=r"names \['top'\], not cameras of the dataset"):
        served_world(info, inputs, {"top": "observation.images.left"}, "z", {})
    privileged = {**inputs, "state": {**inputs["state"], "observation.environment_state": [7]}}
    with pytest.raises(ValueError, match="observation.environment_state.*does not serve"):
        served_world(info, privileged, None, "z", {})
    small = {**inputs, "images": {k: [3, 12, 16] for k in inputs["images"]}}
    with pytest.raises(ValueError, match=r"\[3, 12, 16\]; the dataset's camera wrist renders \[3, 24, 32\]"):
        served_world(info, small, None, "z", {})
    with pytest.raises(ValueError, match="not exported by vil"):
        served_world({**info, "vil": None}, inputs, None, "z", {})


def test_a_key_mismatch_fails_before_any_episode(tmp_path, export):
    from vil.evaluate.job import run_eval

    cfg = _cfg(tmp_path, "policy_server.policy=zero", f"policy_server.dataset={export}",
               "policy_server.cameras={left: observation.images.top, wrist: observation.images.wrist}")  # fmt: skip
    with pytest.raises(ValueError, match="no camera is mapped to 'observation.images.left'"):
        run_eval(cfg)
    assert not list((tmp_path / "outputs").rglob("metrics.json"))


@pytest.mark.parametrize(
    "overrides, match",
    [
        (["run_dir=/some/run", "policy_server.checkpoint=/some/ckpt"], "not both"),
        (["policy_server.policy=zero", "workers=2"], r"workers=2 .*one episode at a time"),
        (["policy_server.policy=zero", "query_every=35"], r"query_every=35 .*every step"),
        (["policy_server.policy=zero", "ablate=[exocentric]"], "vil's image encoder"),
        ([], r"needs policy_server.checkpoint=<a LeRobot pretrained_model folder>"),
        (
            ["policy_server.policy=bogus"],
            r"unknown policy_server.policy 'bogus'; valid: \['lerobot', 'zero', 'replay'\]",
        ),
        (["policy_server.policy=zero", "policy_server.python=/no/such/python"], "no such interpreter"),
    ],
)
def test_what_a_served_evaluation_refuses_names_the_value(tmp_path, export, overrides, match):
    from vil.evaluate.job import run_eval

    with pytest.raises((ValueError, FileNotFoundError), match=match):
        run_eval(_cfg(tmp_path, f"policy_server.dataset={export}", *overrides))


# ---------------------------------------------------------------------------------- a failing server
def test_a_server_that_dies_stalls_or_fails_raises_a_clear_error(tmp_path, export):
    log = tmp_path / "server.log"
    with serve_policy(_ps(export), name="zero", threads=1, log_path=log) as served:
        served.runner.reset(1000)
        os.kill(served.runner.server.proc.pid, signal.SIGKILL)
        with pytest.raises(ServerError, match=r"exited \(code -9\) while starting the episode of seed 1001"):
            served.runner.reset(1001)
    with serve_policy(_ps(export, step_timeout=1), name="zero", threads=1, log_path=log) as served:
        server = served.runner.server
        pid = server.proc.pid
        os.kill(pid, signal.SIGSTOP)
        with pytest.raises(
            ServerError,
            match=rf"\(pid {pid}\) did not answer within 1 s while choosing an action \(policy_server.step_timeout\)",
        ):
            served.runner.chunk(np.zeros(14), {s: np.zeros((*HW, 3), np.uint8) for s in served.runner.slots})
        assert server.proc is None  # stopped, not left behind
    with serve_policy(
        _ps(export), name="zero", threads=1, log_path=log
    ) as served:  # a bad request: an error, then on
        with pytest.raises(
            ServerError, match=r"failed while choosing an action: KeyError: .*observation keys"
        ):
            served.runner.server.request(
                {"op": "act"}, {"observation.state": np.zeros(14)}, what="choosing an action"
            )
        assert served.runner.chunk(
            np.zeros(14), {s: np.zeros((*HW, 3), np.uint8) for s in served.runner.slots}
        ).shape == (1, 14)
    bad = tmp_path / "bad.npy"
    np.save(bad, np.zeros((3, 5)))
    with pytest.raises(
        ServerError, match=r"failed while loading the policy: ValueError: .*shape \(3, 5\); want \(T, 14\)"
    ):
        with serve_policy(
            _ps(export, policy="replay", checkpoint=str(bad)), name="r", threads=1, log_path=log
        ):
            pass
    assert "--policy replay" in log.read_text()  # every start is logged with its command


def test_the_server_file_imports_nothing_of_vil():
    code = "import runpy, sys; runpy.run_path(sys.argv[1], run_name='probe'); print(sorted(m for m in sys.modules if m.startswith('vil')))"
    out = subprocess.run(
        [sys.executable, "-c", code, str(Path(wire.__file__))], capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "[]"


# ------------------------------------------------------------------------------------- LeRobot itself
@pytest.mark.slow
@pytest.mark.skipif(
    not (LEROBOT_PY.parents[1] / ".installed").exists(),
    reason="no .venv-lerobot (lerobot 0.4.4: make lerobot-venv)",
)
def test_a_lerobot_act_is_evaluated_through_vil(tmp_path, export):
    """lerobot-train trains an ACT for 2 steps on the export (state + both cameras, no pretrained
    backbone), and vil's evaluator runs it from .venv-lerobot: LeRobot's processors, its action queue."""
    from vil.evaluate.job import run_eval

    train = tmp_path / "train"
    feats = {"observation.state": {"type": "STATE", "shape": [14]},
             **{f"observation.images.{c}": {"type": "VISUAL", "shape": [3, *HW]} for c in ("wrist", "left")}}  # fmt: skip
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "WANDB_MODE": "disabled", "OMP_NUM_THREADS": "1"}
    subprocess.run([str(LEROBOT_PY.parent / "lerobot-train"), "--dataset.repo_id=vil/served_test", f"--dataset.root={export}",
                    "--policy.type=act", "--policy.pretrained_backbone_weights=null", "--policy.device=cpu",
                    "--policy.push_to_hub=false", f"--policy.input_features={json.dumps(feats)}", "--policy.chunk_size=10",
                    "--policy.n_action_steps=10", "--steps=2", "--batch_size=2", "--num_workers=0", "--save_freq=2",
                    "--log_freq=1", "--wandb.enable=false", f"--output_dir={train}"],
                   env=env, check=True, capture_output=True, timeout=600)  # fmt: skip
    ckpt = train / "checkpoints" / "last" / "pretrained_model"
    res = run_eval(_cfg(tmp_path, f"policy_server.python={LEROBOT_PY}", f"policy_server.checkpoint={ckpt}",
                        "policy_server.name=act", "viewpoints=[same]", "n_trials=1"))  # fmt: skip
    m = res["same"]
    assert m["n"] == 1 and m["episodes"][0]["queries"] == STEPS
    ident = m["served"]["identity"]
    assert ident["type"] == "act" and ident["step"] == 2 and ident["dataset"] == str(export)
    assert ident["policy"]["n_action_steps"] == 10 and ident["policy"]["pretrained_backbone_weights"] is None
    assert m["served"]["versions"]["lerobot"] == "0.4.4"
