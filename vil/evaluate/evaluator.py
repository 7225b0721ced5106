"""The evaluator: a list of conditions run over one policy, a vil policy or one served from elsewhere.
`Evaluator(conditions, protocol).run(p)` takes an `EvaluatedPolicy` around a vil.evaluate.rollout
`Runner` (`vil_policy`: a vil policy in this process; `served_policy`: one served from another
environment) and owns the condition loop, the results' layout
(`<folder>/eval/[<tag>/][<checkpoint>/][<look>-look/][ablate-<slots>/][blind-<slots>/]<condition>/` with
metrics.json and videos/), skip-if-done (a condition whose metrics.json holds the same trials of the
same checkpoint from the same camera path, and for a served policy the same one, is kept unless
`overwrite`), each condition's record of where its numbers come from, and the grid report
(grid/summary.json, grid.png). `vil eval` is its command line; user guide: docs/evaluation.md."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

from vil.core.errors import ConfigError
from vil.core.io import atomic_write_json, read_json
from vil.core.plots import plot_grid
from vil.core.runtime import provenance
from vil.evaluate.conditions import Condition, expand_conditions, grid_summary
from vil.evaluate.protocol import EvalProtocol, ResolvedProtocol, resolve_blind
from vil.evaluate.rollout import Runner, evaluate_runner, policy_runner
from vil.evaluate.served import serve_policy
from vil.sim import ViewpointError

__all__ = [
    "EvaluatedPolicy",
    "Evaluation",
    "Evaluator",
    "eval_dir",
    "served_dir",
    "served_policy",
    "vil_policy",
]


def eval_dir(
    folder: str | Path,
    checkpoint: str = "final",
    appearance: str = "robot",
    ablate: Sequence[str] | None = None,
    tag: str | None = None,
    blind: Sequence[str] | None = None,
) -> Path:
    """Where a policy's evaluations of one protocol variant go (module docstring)."""
    base = Path(folder) / "eval"
    base = base / tag if tag else base  # a protocol variant kept beside the default (e.g. steps700)
    base = base if checkpoint == "final" else base / checkpoint
    base = base if appearance == "robot" else base / f"{appearance}-look"
    base = base / ("ablate-" + "+".join(sorted(ablate))) if ablate else base
    return base / ("blind-" + "+".join(sorted(blind))) if blind else base


def served_dir(output_dir: str | Path, name: str) -> Path:
    """A served policy's folder (what a run folder is to a vil policy): its results under eval/."""
    return Path(output_dir) / "served" / name


@dataclass(frozen=True)
class EvaluatedPolicy:
    """What the evaluator evaluates: its `runner`, the `world` it was trained in (its run config, or a
    served policy's stand-in for one: task, viewpoint, data, policy, preprocess), the folder its
    results go under, and what each condition's record says about it."""

    runner: Runner
    world: Mapping[str, Any]
    folder: Path  # a run folder, or served/<name>/
    checkpoint: str = "final"  # final | last | best: which of its checkpoints (eval/<checkpoint>/)
    checkpoint_step: Any = None  # the training step of that checkpoint (skip-if-done compares it)
    ablate: tuple[str, ...] = ()  # the camera slots whose features are ablated (vil's encoder)
    device: str | None = None  # where a vil policy runs (each condition's metrics name it)
    served: Mapping[str, Any] | None = None  # a served policy: its server's identity, versions, ...
    served_checkpoint: str | None = None  # a served policy: the checkpoint its records name

    def same_policy(self, old: Mapping[str, Any]) -> bool:
        """Does a metrics.json name this policy? (a served one: the same type and the same digests
        of what its server loads; a vil one: its checkpoint step, compared with the protocol)"""
        if self.served is None:
            return True

        def key(who):
            ident = (who or {}).get("identity") or {}
            return {k: v for k, v in ident.items() if k == "type" or k.endswith("digest")}

        return old.get("served") is not None and key(old.get("served")) == key(self.served)


class Evaluation(NamedTuple):
    results: dict[str, Any]  # {condition label: metrics (its metrics.json)}
    grid: dict[str, Any] | None  # the grid's summary (grid/summary.json), None without grid points


@dataclass(frozen=True)
class Evaluator:
    """The conditions `names` (vil.evaluate.conditions: options of conf/viewpoint, `parametric` = the
    view `adhoc`, `grid` = the points of `grid`, `grid/<point>`) under `protocol`, whose `ablate` and
    `blind` name cameras as asked (`exocentric` included), resolved for each policy."""

    names: tuple[str, ...]
    protocol: EvalProtocol
    grid: Mapping[str, Sequence[float]] | None = None  # None: conf/eval.yaml's
    adhoc: Mapping[str, Any] | None = None  # None: conf/viewpoint/parametric.yaml as written
    tag: str | None = None  # a protocol variant's folder beside the default (eval/<tag>/)
    overwrite: bool = False
    workers: int = 0  # episodes in N simulation processes (vil policies only; vil.evaluate.batched)
    exact: bool = False  # workers > 0: batch rows queried one by one, bit-identical to workers=0
    progress: bool = True

    def __post_init__(self) -> None:
        tag = self.tag
        if tag is not None and (not str(tag) or "/" in str(tag) or str(tag).startswith(".")):
            raise ConfigError(f"tag={tag!r}: a plain folder name (e.g. steps700), or null for eval/ itself")

    def results_dir(
        self, folder: Path, checkpoint: str = "final", ablate: Sequence[str] = (), blind: Sequence[str] = ()
    ) -> Path:
        return eval_dir(folder, checkpoint, self.protocol.appearance, list(ablate), self.tag, list(blind))

    def run(self, policy: EvaluatedPolicy) -> Evaluation:
        """Every condition, in order: evaluated and written, or kept when done before (`skip-if-done`)."""
        runner = policy.runner
        blind = resolve_blind(self.protocol.blind, runner.slots, runner.exocentric)
        protocol = self.protocol.with_(ablate=tuple(policy.ablate), blind=blind)
        resolved = protocol.resolve(policy.world)  # the one place the policy's defaults are filled in
        base = self.results_dir(policy.folder, policy.checkpoint, protocol.ablate, protocol.blind)
        conditions = expand_conditions(self.names, policy.world["viewpoint"], self.grid, self.adhoc)
        results = {c.label: self._condition(c, policy, resolved, base / c.label) for c in conditions}
        return Evaluation(results, _grid_report(results, policy.world, base / "grid", protocol.n_trials))

    def _condition(
        self, cond: Condition, policy: EvaluatedPolicy, resolved: ResolvedProtocol, out: Path
    ) -> dict[str, Any]:
        """One condition's metrics: its metrics.json when it holds these trials, else its rollouts."""
        f = out / "metrics.json"
        old = read_json(f) if f.exists() else None
        if old is not None and not self.overwrite and self._done(old, cond, policy, resolved):
            print(f"{cond.label}: done before ({old['successes']}/{old['n']}), skipped")
            return old
        res = self._rollouts(cond, policy, resolved, out / "videos")
        res.update(_record(cond, policy))
        f.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_json(f, res)
        if res.get("refused"):
            print(f"{cond.label}: refused ({res['refused']})")
        else:
            print(f"{res['experiment']} {res['task']} {cond.label}: {res['successes']}/{res['n']} success, "
                  f"stages {res['stage_rates']}")  # fmt: skip
        return res

    @staticmethod
    def _done(old, cond: Condition, policy: EvaluatedPolicy, resolved: ResolvedProtocol) -> bool:
        """Does an old metrics.json hold these trials of this policy from this camera path?"""
        same = resolved.same_trials(old, policy.checkpoint_step, cond.path.describe())
        return same and policy.same_policy(old)

    def _rollouts(
        self, cond: Condition, policy: EvaluatedPolicy, resolved: ResolvedProtocol, video_dir: Path
    ) -> dict[str, Any]:
        """The condition's episodes; a grid point from which the scene cannot be seen is recorded as
        refused, not evaluated (any other condition's refusal is an error)."""
        try:
            res = evaluate_runner(
                policy.runner, policy.world, cond.camera, cond.path, resolved, video_dir=video_dir,
                progress=self.progress, workers=self.workers, exact=self.exact,
            )  # fmt: skip
        except ViewpointError as e:
            if cond.group != "grid":
                raise
            return {"refused": str(e), "n": 0, "successes": 0, "success_rate": None, "protocol": {}}
        exact = {"exact": True} if self.exact and self.workers else {}
        return {**res, **({"device": policy.device} if policy.device else {}), **exact}


def _record(cond: Condition, policy: EvaluatedPolicy) -> dict[str, Any]:
    """What a condition's metrics.json says about where its numbers come from."""
    world = policy.world
    served = {"served": dict(policy.served)} if policy.served is not None else {}
    return {
        "condition": cond.label,
        "group": cond.group,
        "grid": {"axis": cond.axis, "offset": cond.offset} if cond.group == "grid" else None,
        "viewpoint_config": cond.viewpoint,  # as configured; the resolved pose: viewpoint_path
        "checkpoint": policy.checkpoint if policy.served is None else policy.served_checkpoint,
        "run_dir": str(policy.folder),
        "weights": world.get("weights"),
        "experiment": world.get("experiment_name"),
        "task": world["task"]["name"],
        "train_seed": world.get("seed"),
        "checkpoint_step": policy.checkpoint_step,
        "provenance": provenance(),  # git commit + dirty, versions, device of this evaluation
        **served,
    }


def _grid_report(results: Mapping[str, Any], world: Mapping[str, Any], gdir: Path, n: int) -> dict | None:
    """With grid points among the results: their summary, written to grid/summary.json, and grid.png."""
    grid = {
        k: v for k, v in results.items() if v.get("group") == "grid" and v.get("success_rate") is not None
    }
    if not grid:
        return None
    summary = grid_summary(grid)
    summary.update(experiment=world.get("experiment_name"), task=world["task"]["name"], n_trials=n)
    gdir.mkdir(parents=True, exist_ok=True)
    atomic_write_json(gdir / "summary.json", summary)
    plot_grid({f"{summary['experiment']} seed{world.get('seed')}": (summary, grid)}, gdir / "grid.png")
    return summary


@contextlib.contextmanager
def vil_policy(
    policy,
    normalizer,
    run_cfg: Mapping[str, Any],
    run_dir: str | Path,
    checkpoint: str = "final",
    *,
    ablate: Sequence[str] = (),
    device: str | None = None,
) -> Iterator[EvaluatedPolicy]:
    """A vil policy (`vil.models.policy_io.load_policy`'s policy, normaliser and run config) of
    `run_dir`'s `checkpoint`, on `device` (default: cuda when available) with the features of `ablate`
    replaced by their training mean; its device and ablation are restored on the way out."""
    step = run_cfg.get("checkpoint_step", run_cfg["trainer"].get("max_steps_resolved"))
    with policy_runner(policy, normalizer, ablate, device) as (runner, ablated):
        yield EvaluatedPolicy(runner, run_cfg, Path(run_dir), checkpoint, step, tuple(ablated),
                              device=str(runner.device))  # fmt: skip


@contextlib.contextmanager
def served_policy(
    cfg: Mapping[str, Any], folder: Path, *, threads: int, log_path: Path
) -> Iterator[EvaluatedPolicy]:
    """The policy `cfg` (the eval config's `policy_server`) serves from another environment
    (vil.evaluate.served), its results under `folder`; the server is closed on the way out."""
    with serve_policy(cfg, name=str(cfg["name"]), threads=threads, log_path=log_path) as served:
        who = {"identity": served.identity, "versions": served.versions, "dataset": served.dataset,
               "python": str(cfg["python"]), "policy": str(cfg["policy"])}  # fmt: skip
        step = served.identity.get("step")
        yield EvaluatedPolicy(served.runner, served.world, Path(folder), checkpoint_step=step, served=who,
                              served_checkpoint=str(cfg.get("checkpoint")))  # fmt: skip
