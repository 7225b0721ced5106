"""A policy served from another Python environment over a pipe: the server and its wire protocol.
vil's evaluator (vil.evaluate.served) runs this file under the other environment's interpreter as
`<python> vil/evaluate/policy_server.py --policy lerobot|zero|replay ...`; it imports nothing of vil and
only numpy at module level, so both sides share this one implementation of the protocol (lerobot only
for `--policy lerobot`; `zero` and `replay` serve the tests). A message is b"VILP", the header's length
(uint32, big-endian), a JSON header and the raw C-order bytes of the arrays it lists, never a pickle;
the server answers `reset`, `act` and `close`, and a request it cannot answer with `error`. The protocol
owns stdout; whatever the policy prints goes to stderr, the server's log. In full: docs/lerobot.md
(Serving LeRobot policies)."""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import struct
import sys
import traceback
from collections.abc import Mapping
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

__all__ = ["PROTOCOL", "DTYPES", "ProtocolError", "read_message", "write_message", "encode", "decode"]

PROTOCOL = 1
MAGIC = b"VILP"
_HEAD = struct.Struct(">4sI")
DTYPES = ("uint8", "float32", "float64", "int64")
MAX_HEADER = 1 << 20  # a header is a few hundred bytes: anything this long is not one
STATE, ACTION, IMAGES = "observation.state", "action", "observation.images."


class ProtocolError(RuntimeError):
    """A message that is not one: bad magic, header, dtype or length."""


# ---------------------------------------------------------------------------------------- protocol
def encode(header: Mapping[str, Any], arrays: Mapping[str, np.ndarray] | None = None) -> bytes:
    """One message's bytes: `header` (JSON-able) plus `arrays` listed in it and appended raw."""
    arrays = {k: np.ascontiguousarray(v) for k, v in (arrays or {}).items()}
    for k, a in arrays.items():
        if a.dtype.name not in DTYPES:
            raise ProtocolError(f"array {k!r} has dtype {a.dtype.name}; the protocol carries {list(DTYPES)}")
    head = {**header, "arrays": [[k, a.dtype.name, list(a.shape)] for k, a in arrays.items()]}
    blob = json.dumps(head).encode()
    return b"".join([_HEAD.pack(MAGIC, len(blob)), blob, *(a.tobytes() for a in arrays.values())])


def _payload_sizes(header: Mapping[str, Any]) -> list[tuple[str, np.dtype, tuple[int, ...], int]]:
    out = []
    for entry in header.get("arrays", []):
        try:
            name, dtype, shape = entry
            shape = tuple(int(s) for s in shape)
        except (TypeError, ValueError):
            raise ProtocolError(f"bad array entry {entry!r} (want [name, dtype, shape])") from None
        if dtype not in DTYPES or any(s < 0 for s in shape):
            raise ProtocolError(f"array {name!r}: dtype {dtype!r} shape {shape}; dtypes: {list(DTYPES)}")
        dt = np.dtype(dtype)
        out.append((str(name), dt, shape, int(np.prod(shape, dtype=np.int64)) * dt.itemsize))
    return out


def decode(read) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """A message from `read(n) -> exactly n bytes`: (header without `arrays`, {name: array})."""
    magic, n = _HEAD.unpack(read(_HEAD.size))
    if magic != MAGIC or n > MAX_HEADER:
        raise ProtocolError(f"not a policy-server message (starts {magic!r}, header of {n} bytes)")
    try:
        header = json.loads(read(n))
    except ValueError as e:
        raise ProtocolError(f"header is not JSON: {e}") from None
    arrays = {}
    for name, dt, shape, size in _payload_sizes(header):
        arrays[name] = np.frombuffer(bytearray(read(size)), dtype=dt).reshape(shape)  # writable (torch)
    header.pop("arrays", None)
    return header, arrays


def read_message(stream: BinaryIO) -> tuple[dict[str, Any], dict[str, np.ndarray]] | None:
    """The next message on a blocking binary stream; None at a clean end (EOF before a message)."""
    first = stream.read(_HEAD.size)
    if not first:
        return None
    buf = [first]

    def read(n: int) -> bytes:
        data = buf.pop() if buf else b""
        while len(data) < n:
            more = stream.read(n - len(data))
            if not more:
                raise EOFError(f"stream ended inside a message ({len(data)} of {n} bytes)")
            data += more
        return data

    return decode(read)


def write_message(stream: BinaryIO, header: Mapping[str, Any], arrays=None) -> None:
    stream.write(encode(header, arrays))
    stream.flush()


# ------------------------------------------------------------------------------------------ policies
def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


def dataset_features(root: Path) -> dict[str, Any]:
    """A LeRobotDataset's state, action and image features (meta/info.json) as the server lists them."""
    info_path = Path(root) / "meta" / "info.json"
    if not info_path.is_file():
        raise FileNotFoundError(f"{info_path}: not a LeRobotDataset folder (no meta/info.json)")
    feats = json.loads(info_path.read_text())["features"]
    images = {
        k: [f["shape"][2], f["shape"][0], f["shape"][1]]
        for k, f in feats.items()
        if f["dtype"] in ("video", "image")
    }  # fmt: skip  (H, W, C) in info.json -> (C, H, W)
    return {"state": {STATE: list(feats[STATE]["shape"])}, "images": images,
            "action": list(feats[ACTION]["shape"])}  # fmt: skip


class ZeroPolicy:
    """Zero actions for a dataset's features: the plumbing without any model."""

    def __init__(self, dataset: Path):
        self.features = dataset_features(dataset)
        self.dim = int(self.features["action"][0])
        self.identity = {"type": "zero", "dataset": str(dataset)}

    def reset(self, seed: int) -> None:
        pass

    def act(self, obs: Mapping[str, Any]) -> np.ndarray:
        return np.zeros(self.dim, np.float64)


class ReplayPolicy(ZeroPolicy):
    """The rows of a (T, A) array, one per step from the start of every episode, then the last one."""

    def __init__(self, dataset: Path, actions: Path):
        super().__init__(dataset)
        self.actions = np.load(actions, allow_pickle=False)
        if self.actions.ndim != 2 or self.actions.shape[1] != self.dim:
            raise ValueError(
                f"{actions}: shape {self.actions.shape}; want (T, {self.dim}) (the dataset's action)"
            )
        self.identity = {"type": "replay", "dataset": str(dataset), "actions": str(actions),
                         "actions_digest": _digest(Path(actions))}  # fmt: skip
        self.t = 0

    def reset(self, seed: int) -> None:
        self.t = 0

    def act(self, obs: Mapping[str, Any]) -> np.ndarray:
        a = self.actions[min(self.t, len(self.actions) - 1)]
        self.t += 1
        return a


class LeRobotPolicy:
    """A LeRobot checkpoint (a `pretrained_model` folder) run the way lerobot-eval runs one: the policy
    and its saved pre/post-processors (normalisation) loaded from the folder, the device override
    lerobot-eval applies, `preprocess_observation` on the raw observation (uint8 HWC -> float32 CHW in
    [0, 1]), then preprocessor -> `select_action` under inference mode -> postprocessor. `reset(seed)`
    is `policy.reset()` (ACT's action queue) plus lerobot's `set_seed`, so an episode's outcome
    depends on its own seed only."""

    def __init__(self, checkpoint: Path, device: str = "cpu"):
        from lerobot.configs.policies import PreTrainedConfig
        from lerobot.policies.factory import get_policy_class, make_pre_post_processors

        checkpoint = Path(checkpoint)
        if not (checkpoint / "config.json").is_file():
            raise FileNotFoundError(
                f"{checkpoint}: no config.json; a LeRobot checkpoint is a pretrained_model folder "
                "(<output_dir>/checkpoints/<step>/pretrained_model)"
            )
        cfg = PreTrainedConfig.from_pretrained(checkpoint)
        cfg.pretrained_path, cfg.device = checkpoint, device
        self.policy = get_policy_class(cfg.type).from_pretrained(checkpoint, config=cfg)
        self.policy.to(device)
        self.policy.eval()
        overrides = {
            "device_processor": {"device": device},
            "rename_observations_processor": {"rename_map": {}},
        }
        self.pre, self.post = make_pre_post_processors(
            cfg, pretrained_path=str(checkpoint), preprocessor_overrides=overrides
        )
        feats = {k: list(f.shape) for k, f in cfg.input_features.items()}
        self.features = {
            "state": {k: s for k, s in feats.items() if not k.startswith(IMAGES)},
            "images": {k: s for k, s in feats.items() if k.startswith(IMAGES)},
            "action": list(cfg.output_features[ACTION].shape),
        }
        self.identity = {"type": cfg.type, **_checkpoint_identity(checkpoint)}
        self.identity["policy"] = {k: getattr(cfg, k) for k in ("chunk_size", "n_action_steps",
                                   "temporal_ensemble_coeff", "pretrained_backbone_weights") if hasattr(cfg, k)}  # fmt: skip

    def reset(self, seed: int) -> None:
        from lerobot.utils.random_utils import set_seed

        self.policy.reset()
        set_seed(int(seed))

    def act(self, obs: Mapping[str, Any]) -> np.ndarray:
        import torch
        from lerobot.envs.utils import preprocess_observation

        raw = {"pixels": {k[len(IMAGES) :]: v for k, v in obs["images"].items()}, "agent_pos": obs[STATE]}
        batch = preprocess_observation(raw)
        batch["task"] = [obs.get("task") or ""]
        batch = self.pre(batch)
        with torch.inference_mode():
            action = self.policy.select_action(batch)
        return self.post(action).to("cpu").numpy()[0]


def _checkpoint_identity(checkpoint: Path) -> dict[str, Any]:
    """Where a checkpoint is, what it is (its config's and weights' digests), its training step and
    the dataset its train_config.json names."""
    out: dict[str, Any] = {
        "checkpoint": str(checkpoint),
        "config_digest": _digest(checkpoint / "config.json"),
    }
    weights = checkpoint / "model.safetensors"
    out["weights_digest"] = _digest(weights) if weights.is_file() else None
    step = checkpoint.resolve().parent.name  # checkpoints/last is a link to checkpoints/<step>
    out["step"] = int(step) if checkpoint.name == "pretrained_model" and step.isdigit() else None
    train = checkpoint / "train_config.json"
    if train.is_file():
        t = json.loads(train.read_text())
        ds = t.get("dataset") or {}
        out.update(dataset=ds.get("root"), repo_id=ds.get("repo_id"), train_seed=t.get("seed"),
                   train_steps=t.get("steps"))  # fmt: skip
    return out


# -------------------------------------------------------------------------------------------- server
def _versions() -> dict[str, str]:
    out = {"python": sys.version.split()[0], "numpy": np.__version__}
    for name in ("torch", "lerobot"):
        mod = sys.modules.get(name)
        if mod is not None:
            out[name] = str(getattr(mod, "__version__", "?"))
    return out


def build_policy(args: argparse.Namespace):
    if args.policy == "lerobot":
        if args.checkpoint is None:
            raise ValueError("--policy lerobot needs --checkpoint <pretrained_model folder>")
        return LeRobotPolicy(Path(args.checkpoint), args.device)
    if args.dataset is None:
        raise ValueError(f"--policy {args.policy} needs --dataset <LeRobotDataset root> (its features)")
    if args.policy == "replay":
        if args.actions is None:
            raise ValueError("--policy replay needs --actions <(T, A) .npy file>")
        return ReplayPolicy(Path(args.dataset), Path(args.actions))
    return ZeroPolicy(Path(args.dataset))


def _observation(header: Mapping[str, Any], arrays: Mapping[str, np.ndarray], features) -> dict[str, Any]:
    """The request's arrays checked against the policy's inputs: every key it takes, nothing else."""
    want = set(features["state"]) | set(features["images"])
    if set(arrays) != want:
        raise KeyError(f"observation keys {sorted(arrays)}; the policy takes {sorted(want)}")
    return {STATE: arrays[STATE], "images": {k: arrays[k] for k in features["images"]},
            "task": header.get("task")}  # fmt: skip


def serve(policy, inp: BinaryIO, out: BinaryIO) -> None:
    """Answer requests on `inp` until `close` or EOF."""
    ready = {"op": "ready", "protocol": PROTOCOL, "identity": policy.identity, "inputs": policy.features,
             "dataset": policy.identity.get("dataset"), "versions": _versions(), "pid": os.getpid()}  # fmt: skip
    write_message(out, ready)
    while (msg := read_message(inp)) is not None:
        header, arrays = msg
        op = header.get("op")
        try:
            if op == "reset":
                policy.reset(int(header["seed"]))
                write_message(out, {"op": "ok"})
            elif op == "act":
                a = np.asarray(policy.act(_observation(header, arrays, policy.features)))
                write_message(out, {"op": "action"}, {ACTION: a})
            elif op == "close":
                write_message(out, {"op": "bye"})
                return
            else:
                raise ValueError(f"unknown request {op!r}; valid: ['reset', 'act', 'close']")
        except Exception as e:  # noqa: BLE001 - the client raises it, naming the request
            write_message(
                out, {"op": "error", "error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc()}
            )


def main(argv: list[str] | None = None) -> None:
    here = os.path.dirname(os.path.abspath(__file__))  # run as a file: its folder must not shadow modules
    sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != here]
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", choices=["lerobot", "zero", "replay"], default="lerobot")
    ap.add_argument("--checkpoint", default=None, help="lerobot: the pretrained_model folder")
    ap.add_argument(
        "--dataset", default=None, help="zero / replay: the LeRobotDataset whose features they take"
    )
    ap.add_argument("--actions", default=None, help="replay: a (T, A) .npy file")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    args = ap.parse_args(argv)
    os.environ.setdefault("HF_HUB_OFFLINE", "1")  # local folders only: nothing is fetched from a hub
    out = os.fdopen(os.dup(sys.stdout.fileno()), "wb")  # the protocol's channel ...
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())  # ... and anything printed goes to the log
    inp = sys.stdin.buffer
    try:
        if args.threads and args.policy == "lerobot":
            import torch

            torch.set_num_threads(args.threads)
        policy = build_policy(args)
    except Exception as e:  # noqa: BLE001 - reported as the first message, then the server exits
        write_message(
            out, {"op": "error", "error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc()}
        )
        raise SystemExit(1) from None
    serve(policy, inp, out)


if __name__ == "__main__":
    main()
