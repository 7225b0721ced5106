"""`run_eval(cfg)`, the work of `vil eval run_dir=<run> viewpoints=[...]`: one policy on every condition.
It checks the composed eval config, builds the policy it names (a run folder's, or one that
`policy_server` serves), hands the conditions (vil.evaluate.conditions: the paper's views, the grid or
any point of it, moving cameras, the ad-hoc `parametric` view) and the probes (`ablate=[<slot>]`: that
camera's frozen trunk features replaced by their training mean; `blind=[<slot>]`: the camera shows
another episode's first frame) to vil.evaluate.evaluator, and prints the summary. It writes
`<run>/eval/<condition>/metrics.json` per condition, videos of the first trials and the grid's summary
and plot; conditions finished with the same protocol are skipped, so an interrupted evaluation resumes.
User guide: docs/evaluation.md."""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf

from vil.core.config import ensure_render_backend, to_dict
from vil.core.errors import ConfigError
from vil.core.validate import startup
from vil.evaluate.conditions import PARAMETRIC
from vil.evaluate.evaluator import EvaluatedPolicy, Evaluator, served_dir, served_policy, vil_policy
from vil.evaluate.protocol import EvalProtocol
from vil.models.policy_io import load_policy

__all__ = ["run_eval"]


def run_eval(cfg: DictConfig) -> dict[str, Any]:
    """Evaluate a run folder's policy on every condition of `cfg.viewpoints`; {condition: metrics}.
    A condition whose metrics.json already holds the same trials is skipped (`overwrite=true` redoes it).
    Without `run_dir`: the policy `policy_server` serves from another environment (vil.evaluate.served),
    its results under <paths.output_dir>/served/<policy_server.name>/eval/<condition>/metrics.json."""
    startup(cfg, "eval")
    _check_adhoc_view(cfg)
    served = OmegaConf.is_missing(cfg, "run_dir")
    if served:
        _check_served(cfg)
    else:
        _check_one_policy(cfg)
    ensure_render_backend()
    evaluator = Evaluator(
        tuple(str(v) for v in cfg.viewpoints), EvalProtocol.from_config(cfg),
        grid=to_dict(cfg.grid) if cfg.get("grid") else None,
        adhoc=to_dict(cfg.viewpoint) if cfg.get("viewpoint") else None,  # what `parametric` stands for
        tag=None if cfg.get("tag") is None else str(cfg.tag), overwrite=bool(cfg.overwrite),
        workers=int(cfg.get("workers", 0)), exact=bool(cfg.get("exact", False)), progress=bool(cfg.progress),
    )  # fmt: skip
    with _served(cfg, evaluator) if served else _vil(cfg) as policy:
        evaluation = evaluator.run(policy)
    if evaluation.grid is not None:
        _print_grid(evaluation.grid)
    return evaluation.results


def _vil(cfg: DictConfig) -> contextlib.AbstractContextManager[EvaluatedPolicy]:
    """The policy of the run folder `run_dir` at `checkpoint`."""
    torch.set_num_threads(int(cfg.threads))
    run_dir, ck = Path(cfg.run_dir), str(cfg.checkpoint)
    policy, norm, run_cfg = load_policy(run_dir, ck, trust_pickle=bool(cfg.get("trust_pickle", False)))
    ablate = [str(s) for s in cfg.get("ablate") or []]
    return vil_policy(policy, norm, run_cfg, run_dir, ck, ablate=ablate, device=cfg.get("device"))


def _served(cfg: DictConfig, evaluator: Evaluator) -> contextlib.AbstractContextManager[EvaluatedPolicy]:
    """The policy `policy_server` serves, its server's log beside its results."""
    ps = cfg.policy_server
    folder = served_dir(cfg.paths.output_dir, str(ps.name))
    log = evaluator.results_dir(folder) / "policy_server.log"
    return served_policy(to_dict(ps), folder, threads=int(cfg.threads), log_path=log)


def _check_one_policy(cfg: DictConfig) -> None:
    """A run folder, or a served policy: not both."""
    if (cfg.get("policy_server") or {}).get("checkpoint"):
        raise ConfigError(
            f"run_dir={cfg.run_dir} and policy_server.checkpoint={cfg.policy_server.checkpoint}: evaluate "
            "either a vil run (run_dir) or a served policy (policy_server.*), not both"
        )


def _check_served(cfg: DictConfig) -> None:
    """What a served policy cannot do: vil's feature ablation, batched workers, vil's chunking."""
    bad = {
        "ablate": (list(cfg.get("ablate") or []), "the feature ablation needs vil's image encoder"),
        "workers": (int(cfg.get("workers", 0)), "it serves one episode at a time (workers=0)"),
        "query_every": (
            cfg.get("query_every"),
            "it chunks its own actions and is asked every step (null or 1)",
        ),
        "temporal_ensemble": (bool(cfg.get("temporal_ensemble")), "its own config ensembles, if at all"),
        "checkpoint": (cfg.checkpoint, "a served checkpoint is policy_server.checkpoint (final)"),
    }
    ok = {
        "ablate": [],
        "workers": 0,
        "query_every": (None, 1),
        "temporal_ensemble": False,
        "checkpoint": "final",
    }
    for key, (value, why) in bad.items():
        if value != ok[key] and not (isinstance(ok[key], tuple) and value in ok[key]):
            raise ConfigError(f"{key}={value} with a served policy (policy_server.*): {why}")


def _viewpoint_overrides() -> list[str]:
    """The running Hydra job's command-line overrides that set the ad-hoc view (`viewpoint...`)."""
    try:
        from hydra.core.hydra_config import HydraConfig

        if not HydraConfig.initialized() or HydraConfig.get().job.config_name != "eval":
            return []
        task = list(HydraConfig.get().overrides.task)
    except Exception:
        return []
    keys = [o.split("=", 1)[0].lstrip("+~") for o in task]
    return [o for o, k in zip(task, keys, strict=True) if k == "viewpoint" or k.startswith("viewpoint.")]


def _check_adhoc_view(cfg: DictConfig) -> None:
    """`viewpoint.*` on the command line sets the ad-hoc view, which only `parametric` evaluates."""
    if (set_by := _viewpoint_overrides()) and PARAMETRIC not in [str(v) for v in cfg.viewpoints]:
        raise ConfigError(
            f"{set_by} set the ad-hoc view, which only the condition {PARAMETRIC!r} evaluates, but "
            f"viewpoints={list(cfg.viewpoints)} does not list it: add it (viewpoints=[{PARAMETRIC}]) or drop them"
        )


def _print_grid(summary: dict[str, Any]) -> None:
    def side(v):
        return "never (within the grid)" if v is None else f"{v:+g} deg"

    print(
        f"grid: AUC {summary.get('auc', float('nan')):.3f}; azimuth offset where success first falls below "
        f"50 %: negative side {side(summary['first_below_negative'])}, positive side "
        f"{side(summary['first_below_positive'])}"
    )
