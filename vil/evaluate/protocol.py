"""The evaluation protocol, resolved once: trials (seeds), length, how the policy is queried, the look.
`EvalProtocol.from_config(cfg)` reads vil.eval's config (or a sweep's `sweep` section) and
`.resolve(run_cfg)` fills in the run's task and policy to concrete numbers, whose `.record()` is
metrics.json's `protocol`. The one object is shared by the rollouts (`evaluate_runner`), the evaluator's
skip-if-done check and a sweep cell's `result.json`, so the three can never disagree on a default such
as `query_every` or `max_steps`. User guide: docs/evaluation.md (The protocol)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from vil.core.errors import ConfigError

__all__ = [
    "EvalProtocol",
    "ResolvedProtocol",
    "DEFAULT_QUERY_EVERY",
    "NOISE",
    "BLIND_SEED_OFFSET",
    "resolve_blind",
]

DEFAULT_QUERY_EVERY = 35  # ACT's chunk execution in the authors' sim protocol (35 of each 100-chunk)
# How a stochastic policy's sampling noise is drawn (the protocol of its results): from a generator
# seeded by each episode's own seed. Diffusion results recorded before had one generator for a whole
# condition, so they do not count as the same protocol.
NOISE = "per_episode_seed"
# The exocentric-blind probe (`blind`): a blinded slot is shown, at every query, the frame its camera saw
# at the start of the episode of evaluation seed + BLIND_SEED_OFFSET (another cube position): a real
# scene from the evaluated view that carries nothing of the episode being run.
BLIND_SEED_OFFSET = 10007


def resolve_blind(names: Sequence[str], slots: Sequence[str], exocentric: str | None) -> tuple[str, ...]:
    """`blind` camera names → the policy's slots (`exocentric` = the slot fed the evaluated view)."""
    out = []
    for s in names:
        s = exocentric if s == "exocentric" and exocentric else s
        if s not in slots:
            raise ConfigError(
                f"blind={list(names)}: no camera slot {s!r}; the policy's slots are {list(slots)}"
            )
        out.append(s)
    return tuple(sorted(set(out)))


@dataclass(frozen=True)
class EvalProtocol:
    """What an evaluation was asked for; `None` = the run's own (task's eval_len, policy's query_every)."""

    n_trials: int = 20
    seed: int = 1000
    max_steps: int | None = None
    query_every: int | None = None
    temporal_ensemble: bool = False
    appearance: str = "robot"
    ablate: tuple[str, ...] = ()
    blind: tuple[str, ...] = ()
    videos: int = 0
    video_stride: int = 2
    conditions: tuple[str, ...] = field(default=("same",))

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> EvalProtocol:
        """From `vil.eval`'s config (`viewpoints`, `n_trials`, ...) or a sweep section (`conditions`,
        `n_trials`, `eval_seed`, ...)."""
        g = cfg.get
        conditions = g("viewpoints") if g("viewpoints") is not None else g("conditions")
        p = cls(
            n_trials=int(g("n_trials", 20)),
            seed=int(g("seed") if g("eval_seed") is None else g("eval_seed")),
            max_steps=None if g("max_steps") is None else int(g("max_steps")),
            query_every=None if g("query_every") is None else int(g("query_every")),
            temporal_ensemble=bool(g("temporal_ensemble", False)),
            appearance=str(g("appearance", "robot")),
            ablate=tuple(str(s) for s in (g("ablate") or [])),
            blind=tuple(str(s) for s in (g("blind") or [])),
            videos=int(g("videos", 0)),
            video_stride=int(g("video_stride", 2)),
            conditions=tuple(str(c) for c in (conditions or ["same"])),
        )
        p.check()
        return p

    def check(self) -> None:
        bad = {
            "n_trials": self.n_trials < 1,
            "max_steps": self.max_steps is not None and self.max_steps < 1,
            "query_every": self.query_every is not None and self.query_every < 1,
            "videos": self.videos < 0,
            "video_stride": self.video_stride < 1,
        }
        for k, is_bad in bad.items():
            if is_bad:
                raise ConfigError(f"{k}={getattr(self, k)}: must be >= {0 if k == 'videos' else 1}")

    @property
    def seeds(self) -> list[int]:
        return [self.seed + i for i in range(self.n_trials)]

    def with_(self, **changes: Any) -> EvalProtocol:
        return replace(self, **changes)

    def sweep_record(self) -> dict[str, Any]:
        """The protocol a sweep cell's result.json names (what decides whether a done cell is skipped)."""
        return {
            "conditions": list(self.conditions),
            "n_trials": self.n_trials,
            "seed": self.seed,
            "max_steps": self.max_steps,
            "videos": self.videos,
        }

    def resolve(self, run_cfg: Mapping[str, Any], ablate: Sequence[str] | None = None) -> ResolvedProtocol:
        """The concrete protocol for one run: its task's episode length and its policy's query period
        where this protocol leaves them to the run; `ablate`: the slots actually ablated (the
        encoder's own resolution of `exocentric`), else this protocol's."""
        task, pcfg = run_cfg["task"], run_cfg["policy"]
        steps = self.max_steps or task.get("eval_len")
        if not steps:
            from vil.sim import get_task

            steps = get_task(task["name"]).eval_len
        pre = run_cfg.get("preprocess") or {}
        from vil.align import is_active

        return ResolvedProtocol(
            base=self,
            max_steps=int(steps),
            query_every=int(self.query_every or pcfg.get("query_every") or DEFAULT_QUERY_EVERY),
            gripper_filter=tuple(pcfg["gripper_filter"]) if pcfg.get("gripper_filter") else None,
            preprocess=str(pre.get("name", "none")) if is_active(pre) else "none",
            ablate=tuple(sorted(ablate if ablate is not None else self.ablate)),
            noise=NOISE if pcfg.get("name") == "diffusion" else None,
        )


@dataclass(frozen=True)
class ResolvedProtocol:
    """An `EvalProtocol` made concrete for one run (what its rollouts do and its metrics say)."""

    base: EvalProtocol
    max_steps: int
    query_every: int
    gripper_filter: tuple[float, float] | None
    preprocess: str
    ablate: tuple[str, ...]
    noise: str | None

    def __getattr__(self, name: str) -> Any:  # n_trials, seed, seeds, appearance, ... of the base
        return getattr(self.base, name)

    def record(self) -> dict[str, Any]:
        """metrics.json's `protocol` (the format results have always had: optional keys only when set)."""
        b = self.base
        return {
            "seeds": [b.seed, b.seed + b.n_trials - 1],
            "max_steps": self.max_steps,
            "query_every": self.query_every,
            "temporal_ensemble": b.temporal_ensemble,
            "gripper_filter": list(self.gripper_filter) if self.gripper_filter else None,
            **({"appearance": b.appearance} if b.appearance != "robot" else {}),
            **({"preprocess": self.preprocess} if self.preprocess != "none" else {}),
            **({"ablate": list(self.ablate)} if self.ablate else {}),
            **({"blind": list(b.blind), "blind_seed_offset": BLIND_SEED_OFFSET} if b.blind else {}),
            **({"noise": self.noise} if self.noise else {}),
        }

    def same_trials(self, metrics: Mapping[str, Any], checkpoint_step: Any, viewpoint_path: Any) -> bool:
        """Does a condition's metrics.json hold exactly these trials (same seeds, length, query period,
        look, alignment, ablation, noise) of the same checkpoint from the same camera path?"""
        p = metrics.get("protocol", {})
        mine = self.record()
        keys = ("seeds", "max_steps", "query_every", "temporal_ensemble")
        return (
            all(p.get(k) == mine.get(k) for k in keys)
            and p.get("appearance", "robot") == self.base.appearance
            and p.get("preprocess", "none") == self.preprocess
            and list(p.get("ablate", [])) == list(self.ablate)
            and list(p.get("blind", [])) == list(self.base.blind)
            and p.get("noise") == self.noise
            and metrics.get("checkpoint_step") == checkpoint_step
            and metrics.get("viewpoint_path") == viewpoint_path
        )
