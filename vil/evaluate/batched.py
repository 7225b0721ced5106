"""The batched evaluator's main-process side: N env worker processes, one batched policy query per step.
Each worker (vil.evaluate.closed_loop.env_worker) runs `run_episode` on its own `AlohaEnv` and blocks
when it needs an action chunk; this process waits until every worker with an episode in flight is
blocked on a query (or has finished and taken the next seed) and answers them all with one
`PolicyRunner.chunk_batch` call, rows in episode order. Under chunk execution every env queries at t %
query_every == 0 and finished episodes drop out (their worker's next seed queries at its own steps);
under temporal ensembling every env queries every step. Each episode's sampling noise comes from a
generator seeded with its seed, as in the serial loop, and workers start with 'spawn' (MuJoCo's EGL
contexts and CUDA do not survive a fork). User guide: docs/evaluation.md (Speed and exactness)."""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import torch

from vil.evaluate.closed_loop import env_worker

__all__ = ["run_batched"]

START_METHOD = "spawn"


class _WorkerDied(RuntimeError):
    pass


def _recv(conn, proc, what: str):
    try:
        msg = conn.recv()
    except EOFError:
        proc.join(timeout=5)
        raise _WorkerDied(f"env worker {proc.name} exited (code {proc.exitcode}) while {what}") from None
    if msg[0] == "error":
        exc, tb = msg[1], msg[2]
        if isinstance(exc, BaseException):
            exc.add_note(f"raised in env worker {proc.name}:\n{tb}")
            raise exc
        raise RuntimeError(f"env worker {proc.name} failed:\n{tb}")
    return msg


def _start_workers(n_workers: int, env_kwargs, episode_kwargs, setup) -> tuple[list, list]:
    """`n_workers` env processes (`env_worker`) and this process's ends of their pipes."""
    ctx = mp.get_context(START_METHOD)
    procs, conns = [], []
    for w in range(n_workers):
        parent, child = ctx.Pipe()
        p = ctx.Process(
            target=env_worker,
            args=(child, env_kwargs, episode_kwargs, {**setup, "parent_pid": os.getpid()}),
            name=f"vil-env-{w}",
            daemon=True,
        )
        p.start()
        child.close()
        procs.append(p)
        conns.append(parent)
    return procs, conns


class _Episodes:
    """Which worker runs which episode: the next seed goes to a worker as soon as it is free, and a
    worker's frames and finished record go to the episode's callbacks."""

    def __init__(self, seeds, conns, procs, frame_cb, finished):
        self.seeds, self.conns, self.procs = seeds, conns, procs
        self.frame_cb, self.finished = frame_cb, finished
        self.episodes: list[dict[str, Any] | None] = [None] * len(seeds)
        self.gens: dict[int, torch.Generator] = {}  # each episode's sampling noise, seeded by its seed
        self.callbacks: dict[int, Callable | None] = {}
        self.busy: dict[int, int] = {}  # worker -> episode in flight
        self.todo = list(range(len(seeds)))

    def assign(self, w: int) -> None:
        if not self.todo:
            self.busy.pop(w, None)
            return
        i = self.todo.pop(0)
        self.busy[w] = i
        self.gens[i] = torch.Generator().manual_seed(int(self.seeds[i]))
        cb, rec = self.frame_cb(i)
        self.callbacks[i] = cb
        self.conns[w].send(("episode", i, int(self.seeds[i]), cb is not None, rec))

    def handle(self, w: int, msg: tuple) -> None:
        """A worker's frame (to its episode's `on_frame`) or finished episode (then its next seed)."""
        if msg[0] == "frame":
            self.callbacks[msg[1]](msg[2], msg[3])
        elif msg[0] == "done":
            i = msg[1]
            self.episodes[i] = msg[2]
            self.gens.pop(i, None)
            self.callbacks.pop(i, None)
            self.finished(i)
            self.assign(w)
        else:
            raise RuntimeError(f"env worker {self.procs[w].name}: unexpected message {msg[0]!r}")


def _answer(runner, conns, waiting: dict[int, tuple], gens, rowwise: bool) -> None:
    """One batched policy query for every waiting worker, rows in episode order (deterministic)."""
    rows = sorted(waiting.items(), key=lambda kv: kv[1][1])
    chunks = runner.chunk_batch(
        [m[2] for _, m in rows],
        [m[3] for _, m in rows],
        [m[4] for _, m in rows],
        [gens[m[1]] for _, m in rows],
        rowwise=rowwise,
    )
    for (w, _), c in zip(rows, chunks, strict=True):
        conns[w].send(("chunk", c))


def _add_counters(aligners: Mapping[str, Any] | None, stats: dict[str, dict]) -> None:
    """A closing worker's aligner counters (slot -> counter name -> {key: value}) added to this
    process's aligners' (`stats`, `seconds`)."""
    for s, counters in stats.items():
        al = (aligners or {}).get(s)
        for k, vals in counters.items():
            target = getattr(al, k, None)
            if isinstance(target, dict):
                for key, v in vals.items():
                    target[key] = target.get(key, 0) + v


def _stop_workers(procs, conns, clean: bool) -> None:
    """Join every worker (briefly if something failed), terminating any still alive, and close the pipes."""
    for p, c in zip(procs, conns, strict=True):
        p.join(timeout=10 if clean else 0.1)
        if p.is_alive():
            p.terminate()
            p.join(timeout=5)
        c.close()


def run_batched(
    runner,
    n_workers: int,
    seeds: Sequence[int],
    env_kwargs: dict[str, Any],
    episode_kwargs: dict[str, Any],
    setup: dict[str, Any],
    frame_cb: Callable[[int], tuple[Callable | None, int | None]],
    finished: Callable[[int], Any],
    aligners: Mapping[str, Any] | None = None,
    rowwise: bool = False,
    info: dict[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """Episodes i = 0..len(seeds)-1 (seed seeds[i]) over `n_workers` env processes; records in order.

    `frame_cb(i)` -> (on_frame(t, frames) or None, record_every) of episode i; `finished(i)` is called
    when it is done. `aligners`: this process's aligner objects, whose counters (`stats`, `seconds`)
    get the workers' added. `rowwise`: batch-1 queries (bit-identical to the serial loop). `info`
    (optional dict) receives `worker_start_seconds` (until every env was built) and `batches` (the
    number of batched queries)."""
    t0 = time.perf_counter()
    procs, conns = _start_workers(n_workers, env_kwargs, episode_kwargs, setup)
    book = _Episodes(seeds, conns, procs, frame_cb, finished)
    ok = False
    try:
        for w in range(n_workers):
            _recv(conns[w], procs[w], "starting")
        if info is not None:
            info.update(worker_start_seconds=time.perf_counter() - t0, batches=0)
        for w in range(n_workers):
            book.assign(w)
        while book.busy:
            waiting: dict[int, tuple] = {}  # worker -> its query message
            for w in list(book.busy):
                while w in book.busy and w not in waiting:
                    msg = _recv(conns[w], procs[w], f"running episode {book.busy[w]}")
                    if msg[0] == "query":
                        waiting[w] = msg
                    else:
                        book.handle(w, msg)
            if waiting:
                _answer(runner, conns, waiting, book.gens, rowwise)
                if info is not None:
                    info["batches"] += 1
        for w in range(n_workers):
            conns[w].send(("close",))
            _add_counters(aligners, _recv(conns[w], procs[w], "closing")[1])
        ok = True
    finally:
        _stop_workers(procs, conns, clean=ok)
    return book.episodes  # type: ignore[return-value]
