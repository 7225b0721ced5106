"""A policy from another Python environment under vil's evaluator: the server process and its runner.
`serve_policy(cfg.policy_server, ...)` starts vil/evaluate/policy_server.py under that environment's
interpreter (LeRobot's venv), waits for the policy to load and returns a `ServedPolicy`: a
`ServedRunner` that `evaluate_runner` queries like a `PolicyRunner`, every control step (the policy
chunks its own actions; one episode at a time, so `workers` must be 0), and the world the policy was
trained in, read from its LeRobotDataset's info.json. vil keeps the conditions, seeds, simulation,
rendering and metrics; only the policy call crosses. A server that exits, stalls past `step_timeout` or
answers with an error raises `ServerError` naming what it was doing, with the last lines of its log (its
stderr, beside the results). User guide: docs/lerobot.md (Serving LeRobot policies)."""

from __future__ import annotations

import contextlib
import logging
import os
import select
import subprocess
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vil.core.errors import MissingFileError
from vil.evaluate import policy_server as wire

__all__ = ["ServerError", "PolicyServer", "ServedRunner", "ServedPolicy", "serve_policy", "served_world",
           "SERVER_SCRIPT", "POLICIES"]  # fmt: skip

log = logging.getLogger(__name__)

SERVER_SCRIPT = Path(wire.__file__).resolve()
POLICIES = ("lerobot", "zero", "replay")  # what the server runs (policy_server.policy)


class ServerError(RuntimeError):
    """The policy server exited, stalled past its timeout, or could not answer a request."""


class PolicyServer:
    """The server subprocess and its pipe: `start()` -> its ready message, `request()`, `close()`."""

    def __init__(self, command: Sequence[str], log_path: Path, start_timeout: float, step_timeout: float):
        self.command, self.log_path = [str(c) for c in command], Path(log_path)
        self.start_timeout, self.step_timeout = float(start_timeout), float(step_timeout)
        self.proc: subprocess.Popen | None = None

    def start(self) -> dict[str, Any]:
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.log_path, "ab") as log_file:  # the child keeps its own handle
            log_file.write(f"--- {time.strftime('%Y-%m-%d %H:%M:%S')} {' '.join(self.command)}\n".encode())
            log_file.flush()
            env = {**os.environ, "PYTHONUNBUFFERED": "1"}
            self.proc = subprocess.Popen(self.command, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                         stderr=log_file, bufsize=0, env=env)  # fmt: skip
        os.set_blocking(self.proc.stdin.fileno(), False)  # writes wait in select, under the timeout
        header, _ = self._receive("loading the policy", self.start_timeout, "policy_server.start_timeout")
        if header.get("op") != "ready" or header.get("protocol") != wire.PROTOCOL:
            self.kill()
            raise ServerError(
                f"the policy server's first message is {header.get('op')!r} (protocol "
                f"{header.get('protocol')!r}); want 'ready' with protocol {wire.PROTOCOL}{self._tail()}"
            )
        log.info("policy server pid %s ready: %s", self.proc.pid, header.get("identity"))
        return header

    def request(self, header: Mapping[str, Any], arrays=None, what: str | None = None):
        """Send one request, return the reply (header, arrays)."""
        what = what or f"answering {header.get('op')!r}"
        if self.proc is None or self.proc.poll() is not None:
            self._died(what)
        self._send(wire.encode(header, arrays), what)
        return self._receive(what, self.step_timeout, "policy_server.step_timeout")

    def close(self, timeout: float = 10.0) -> None:
        """Ask the server to exit; kill it when it does not within `timeout` seconds."""
        if self.proc is None:
            return
        try:
            if self.proc.poll() is None:
                self._send(wire.encode({"op": "close"}), "closing", timeout)
                self._receive("closing", timeout, "close")
                self.proc.wait(timeout=timeout)
        except (ServerError, subprocess.TimeoutExpired):
            pass
        finally:
            self.kill()

    def kill(self) -> None:
        p, self.proc = self.proc, None
        if p is None:
            return
        if p.poll() is None:
            p.kill()
            p.wait(timeout=10)
        for f in (p.stdin, p.stdout):
            with contextlib.suppress(OSError):
                f.close()

    # ------------------------------------------------------------------------------------ plumbing
    def _send(self, data: bytes, what: str, timeout: float | None = None) -> None:
        fd, view = self.proc.stdin.fileno(), memoryview(data)
        deadline = time.monotonic() + (self.step_timeout if timeout is None else timeout)
        while view:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([], [fd], [], left)[1]:
                self._timed_out(what, self.step_timeout, "policy_server.step_timeout")
            try:
                view = view[os.write(fd, view) :]
            except BlockingIOError:
                continue
            except (BrokenPipeError, ConnectionResetError):
                self._died(what)

    def _receive(self, what: str, timeout: float, knob: str):
        fd, deadline = self.proc.stdout.fileno(), time.monotonic() + timeout

        def read(n: int) -> bytes:
            buf = bytearray()
            while len(buf) < n:
                left = deadline - time.monotonic()
                if left <= 0 or not select.select([fd], [], [], left)[0]:
                    self._timed_out(what, timeout, knob)
                chunk = os.read(fd, n - len(buf))
                if not chunk:
                    self._died(what)
                buf += chunk
            return bytes(buf)

        try:
            header, arrays = wire.decode(read)
        except wire.ProtocolError as e:
            self.kill()
            raise ServerError(
                f"the policy server sent a malformed message while {what}: {e}{self._tail()}"
            ) from None
        if header.get("op") == "error":
            tb = str(header.get("traceback") or "").rstrip().splitlines()[-6:]
            raise ServerError(
                f"the policy server failed while {what}: {header.get('error')}\n" + "\n".join(tb)
            )
        return header, arrays

    def _died(self, what: str):
        code = None
        if self.proc is not None:
            with contextlib.suppress(subprocess.TimeoutExpired):
                code = self.proc.wait(timeout=5)
        self.kill()
        raise ServerError(f"the policy server exited (code {code}) while {what}{self._tail()}")

    def _timed_out(self, what: str, timeout: float, knob: str):
        pid = self.proc.pid if self.proc is not None else None
        self.kill()  # out of step with its requests: no use going on with it
        raise ServerError(
            f"the policy server (pid {pid}) did not answer within {timeout:g} s while {what} ({knob}); "
            f"it was stopped{self._tail()}"
        )

    def _tail(self, lines: int = 15) -> str:
        try:
            text = self.log_path.read_text(errors="replace").rstrip().splitlines()[-lines:]
        except OSError:
            return ""
        return (
            f"; its log {self.log_path} ends:\n" + "\n".join(text)
            if text
            else f" (log {self.log_path} empty)"
        )


class ServedRunner:
    """`PolicyRunner`'s interface on a served policy: `slots` (vil cameras) fed under their LeRobot
    keys, `exocentric`, `reset(seed)` (a new episode), `chunk(...)` -> (1, A): one action per query."""

    pose_slots: list[str] = []

    def __init__(self, server: PolicyServer, keys: Mapping[str, str], exocentric: str | None, task_text: str):
        self.server, self.keys, self.exocentric, self.task_text = server, dict(keys), exocentric, task_text
        self.slots = list(self.keys)

    def reset(self, seed: int) -> None:
        self.server.request({"op": "reset", "seed": int(seed)}, what=f"starting the episode of seed {seed}")

    def chunk(self, qpos: np.ndarray, frames: Mapping[str, np.ndarray], poses=None) -> np.ndarray:
        arrays = {wire.STATE: np.asarray(qpos, np.float64)}
        arrays.update({k: np.asarray(frames[s], np.uint8) for s, k in self.keys.items()})
        _, out = self.server.request({"op": "act", "task": self.task_text}, arrays, what="choosing an action")
        return np.asarray(out[wire.ACTION], np.float64)[None]

    def chunk_batch(self, qpos, frames, poses, generators, rowwise: bool = False) -> list[np.ndarray]:
        if len(qpos) != 1:
            raise ValueError(
                f"a served policy answers one episode at a time ({len(qpos)} asked at once): "
                "evaluate it with workers=0"
            )
        return [self.chunk(qpos[0], frames[0], poses[0])]


@dataclass
class ServedPolicy:
    """What `serve_policy` yields: the runner, the world it was trained in (shaped as a vil run's
    config: task, viewpoint, data, policy, preprocess), and the server's identity of the policy."""

    runner: ServedRunner
    world: dict[str, Any]
    identity: dict[str, Any]
    versions: dict[str, Any]
    dataset: str


def server_command(cfg: Mapping[str, Any], threads: int) -> list[str]:
    """The server's command line from `policy_server` (conf/eval.yaml)."""
    policy, ckpt, ds = str(cfg["policy"]), cfg.get("checkpoint"), cfg.get("dataset")
    if policy not in POLICIES:
        raise ValueError(f"unknown policy_server.policy {policy!r}; valid: {list(POLICIES)}")
    python = Path(str(cfg["python"]))
    if not (python.is_file() and os.access(python, os.X_OK)):
        raise MissingFileError(
            f"policy_server.python={python}: no such interpreter; the environment that serves the policy "
            "(LeRobot's: make lerobot-venv)"
        )
    cmd = [str(python), str(SERVER_SCRIPT), "--policy", policy, "--threads", str(int(threads))]
    if policy in ("lerobot", "replay") and not ckpt:
        what = "a LeRobot pretrained_model folder" if policy == "lerobot" else "a (T, A) .npy of actions"
        raise ValueError(f"policy_server.policy={policy} needs policy_server.checkpoint=<{what}>")
    if policy == "lerobot":
        cmd += ["--checkpoint", str(ckpt), "--device", str(cfg.get("device") or "cpu")]
    else:
        if not ds:
            raise ValueError(
                f"policy_server.policy={policy} needs policy_server.dataset=<LeRobotDataset root>"
            )
        cmd += ["--dataset", str(ds)] + (["--actions", str(ckpt)] if policy == "replay" else [])
    return cmd


@contextlib.contextmanager
def serve_policy(
    cfg: Mapping[str, Any], *, name: str, threads: int, log_path: Path
) -> Iterator[ServedPolicy]:
    """Start the server of `cfg` (the eval config's `policy_server`), check its inputs against the world
    of its training dataset, yield the `ServedPolicy`; the server is closed on the way out."""
    server = PolicyServer(server_command(cfg, threads), log_path, cfg["start_timeout"], cfg["step_timeout"])
    try:
        ready = server.start()
        root = cfg.get("dataset") or ready.get("dataset")
        if not root:
            raise ValueError(
                "the policy's training dataset is unknown (its checkpoint has no train_config.json): set "
                "policy_server.dataset=<the LeRobotDataset root it was trained on>"
            )
        from vil.data.lerobot import LeRobotFolder

        folder = LeRobotFolder.open(root)
        world, keys, exo = served_world(
            folder.info, ready["inputs"], cfg.get("cameras"), name, ready["identity"]
        )
        task_text = folder.tasks[0] if folder.tasks else world["task"]["name"]
        yield ServedPolicy(ServedRunner(server, keys, exo, task_text), world, ready["identity"],
                           ready.get("versions") or {}, str(root))  # fmt: skip
    finally:
        server.close()


def served_world(
    info: Mapping[str, Any],
    inputs: Mapping[str, Any],
    cameras: Mapping[str, str] | None,
    name: str,
    identity: Mapping[str, Any],
) -> tuple[dict[str, Any], dict[str, str], str | None]:
    """(world, slot -> image key, exocentric slot) of a policy with `inputs` (the server's: state and
    image features) trained on the dataset whose meta/info.json is `info`. Raises ValueError naming
    what does not match (an image key no camera maps to, a size, an input vil does not serve)."""
    vil = info.get("vil")
    if not vil or not (vil.get("dataset") or {}).get("task"):
        raise ValueError(
            "the policy's training dataset was not exported by vil (its meta/info.json has no 'vil' block), "
            "so its task, training view and image size are unknown; export one with "
            "python -m vil.export format=lerobot"
        )
    ident, cams = vil["dataset"], vil["cameras"]
    mapping = {str(c): str(k) for c, k in (cameras or {c: v["key"] for c, v in cams.items()}).items()}
    if unknown := sorted(set(mapping) - set(cams)):
        raise ValueError(
            f"policy_server.cameras names {unknown}, not cameras of the dataset; valid: {list(cams)}"
        )
    extra = sorted(set(inputs["state"]) - {wire.STATE})
    if extra:
        raise ValueError(
            f"the policy takes {extra}, which vil's evaluator does not serve (it serves {wire.STATE!r}: the "
            "joint positions, and camera images); train it on those alone (lerobot-train "
            "--policy.input_features=...)"
        )
    state = (info["features"].get(wire.STATE) or {}).get("shape")
    if wire.STATE in inputs["state"] and list(inputs["state"][wire.STATE]) != list(state or []):
        raise ValueError(
            f"the policy's {wire.STATE} has shape {inputs['state'][wire.STATE]}; the dataset's {state}"
        )
    keys: dict[str, str] = {}
    for key, shape in inputs["images"].items():
        slot = [c for c, k in mapping.items() if k == key]
        if not slot:
            raise ValueError(
                f"the policy takes the images {sorted(inputs['images'])}, but no camera is mapped to {key!r} "
                f"(policy_server.cameras, vil camera -> key: {mapping}); valid vil cameras: {list(cams)}"
            )
        want = [3, int(ident["height"]), int(ident["width"])]
        if list(shape) != want:
            raise ValueError(
                f"the policy's {key} is {list(shape)}; the dataset's camera {slot[0]} renders {want}"
            )
        keys[slot[0]] = key
    exo = [c for c in keys if cams[c].get("role") == "exocentric"]
    if len(exo) > 1:
        raise ValueError(f"the policy takes several exocentric cameras {exo}; the evaluator moves one")
    views = ident.get("viewpoints") or {}
    train_view = views.get(exo[0]) if exo else next(iter(views.values()), None)
    if train_view is None:
        raise ValueError(
            f"the dataset records no viewpoint for its exocentric camera (vil.dataset.viewpoints: {views})"
        )
    world = {
        "task": {"name": ident["task"]},
        "viewpoint": dict(train_view),
        "data": {k: ident[k] for k in ("height", "width", "shadows", "multisample") if k in ident},
        "policy": {"name": f"served_{identity.get('type', 'policy')}", "query_every": 1},
        "preprocess": {},
        "experiment_name": name,
        "seed": identity.get("train_seed"),
        "weights": (identity.get("policy") or {}).get("pretrained_backbone_weights"),
    }
    return world, keys, (exo[0] if exo else None)
