"""`python -m vil.eval run_dir=<run> viewpoints=[same,symmetric,novel,grid,orbit,wobble]`

Any other view from the command line: one grid point at any offset (`viewpoints=[grid/az+20]`,
`grid/el-10`, `grid/dist+0.1`) or the ad-hoc parametric view, the config's `viewpoint` node
(`viewpoints=[parametric] viewpoint.azimuth=-50 viewpoint.elevation=40 viewpoint.distance=1.1`,
results in eval/parametric_az-50_el40_d1.1/); see vil.evaluate.conditions.

`ablate=[exocentric]` (or any camera slot) is the feature-ablation probe: that camera's frozen trunk
features are replaced by their training mean at every query, results under eval/ablate-<slots>/.
`blind=[exocentric]` is the image-level probe, for vil and served policies alike: the camera shows the
frame it saw at the start of another episode at every query, results under eval/blind-<slots>/.

Writes <run>/eval/<condition>/metrics.json per condition (see conf/eval.yaml), videos of the first
trials, and for the grid a summary (area under the success-vs-azimuth curve, first offset below 50 %)
with its plot. Finished conditions with the same protocol are skipped, so an interrupted evaluation
resumes where it stopped.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from vil.config import ensure_render_backend, to_dict
from vil.errors import hydra_entry
from vil.validate import startup

__all__ = ["run_eval", "eval_dir", "served_dir"]


def eval_dir(
    run_dir: str | Path,
    checkpoint: str = "final",
    appearance: str = "robot",
    ablate: list[str] | None = None,
    tag: str | None = None,
    blind: list[str] | None = None,
) -> Path:
    base = Path(run_dir) / "eval"
    base = base / tag if tag else base  # a protocol variant kept beside the default (e.g. steps700)
    base = base if checkpoint == "final" else base / checkpoint
    base = base if appearance == "robot" else base / f"{appearance}-look"
    base = base / ("ablate-" + "+".join(sorted(ablate))) if ablate else base
    return base / ("blind-" + "+".join(sorted(blind))) if blind else base


def _write_json(path: Path, obj: Any) -> None:
    from vil.io import atomic_write_json

    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(path, obj)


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


def run_eval(cfg: DictConfig) -> dict[str, Any]:
    """Evaluate a run folder's policy on every condition of `cfg.viewpoints`; {condition: metrics}.
    A condition whose metrics.json already holds the same trials is skipped (`overwrite=true` redoes it).
    Without `run_dir`: the policy `policy_server` serves from another environment (`_run_served`)."""
    startup(cfg, "eval")
    _check_adhoc_view(cfg)
    ensure_render_backend()
    if OmegaConf.is_missing(cfg, "run_dir"):
        return _run_served(cfg)
    if (cfg.get("policy_server") or {}).get("checkpoint"):
        raise ValueError(
            f"run_dir={cfg.run_dir} and policy_server.checkpoint={cfg.policy_server.checkpoint}: evaluate "
            "either a vil run (run_dir) or a served policy (policy_server.*), not both"
        )
    import torch

    from vil.evaluate.conditions import expand_conditions
    from vil.evaluate.protocol import EvalProtocol, resolve_blind
    from vil.models.policy_io import load_policy

    torch.set_num_threads(int(cfg.threads))
    run_dir, ck, tag = Path(cfg.run_dir), str(cfg.checkpoint), _tag(cfg)
    policy, norm, run_cfg = load_policy(run_dir, ck, trust_pickle=bool(cfg.get("trust_pickle", False)))
    conditions = expand_conditions(list(cfg.viewpoints), run_cfg["viewpoint"], *_views(cfg))
    ckpt_step = run_cfg.get("checkpoint_step", run_cfg["trainer"].get("max_steps_resolved"))
    ablate = policy.encoder.set_ablation([str(s) for s in cfg.get("ablate") or []])
    blind = resolve_blind(
        [str(s) for s in cfg.get("blind") or []], policy.encoder.cameras, policy.encoder.exocentric
    )
    protocol = EvalProtocol.from_config(cfg).with_(ablate=tuple(ablate), blind=blind)
    resolved = protocol.resolve(run_cfg, ablate)  # the one place the run's defaults are filled in
    base = eval_dir(run_dir, ck, protocol.appearance, ablate, tag, list(blind))

    def evaluate(cond, path, video_dir):
        from vil.evaluate.rollout import evaluate_policy

        return evaluate_policy(
            policy, norm, run_cfg, cond.viewpoint["name"], path, protocol, video_dir=video_dir,
            progress=bool(cfg.progress), workers=int(cfg.get("workers", 0)), device=cfg.get("device"),
            exact=bool(cfg.get("exact", False)),
        )  # fmt: skip

    results = _run_conditions(
        cfg, conditions, base, evaluate,
        record=lambda cond: _condition_record(cond, ck, run_dir, run_cfg, ckpt_step),
        done_before=lambda old, path: resolved.same_trials(old, ckpt_step, path.describe()),
    )  # fmt: skip
    _grid_report(results, run_cfg, base / "grid", protocol.n_trials)
    return results


def served_dir(output_dir: str | Path, name: str) -> Path:
    """A served policy's folder (what a run folder is to a vil policy): its results under eval/."""
    return Path(output_dir) / "served" / name


def _run_served(cfg: DictConfig) -> dict[str, Any]:
    """The conditions for a policy served from another environment (conf/eval.yaml `policy_server`,
    vil.evaluate.served): vil's seeds, simulation and metrics files, the policy's `select_action`.
    Results: <paths.output_dir>/served/<policy_server.name>/eval/<condition>/metrics.json."""
    from vil.evaluate.conditions import expand_conditions
    from vil.evaluate.protocol import EvalProtocol, resolve_blind
    from vil.evaluate.rollout import evaluate_runner
    from vil.evaluate.served import serve_policy

    ps = cfg.policy_server
    _check_served(cfg)
    folder = served_dir(cfg.paths.output_dir, str(ps.name))
    protocol = EvalProtocol.from_config(cfg)
    with serve_policy(to_dict(ps), name=str(ps.name), threads=int(cfg.threads),
                      log_path=eval_dir(folder, "final", protocol.appearance, None, _tag(cfg))
                      / "policy_server.log") as served:  # fmt: skip
        runner = served.runner
        protocol = protocol.with_(blind=resolve_blind(protocol.blind, runner.slots, runner.exocentric))
        base = eval_dir(folder, "final", protocol.appearance, None, _tag(cfg), list(protocol.blind))
        world, step = served.world, served.identity.get("step")
        conditions = expand_conditions(list(cfg.viewpoints), world["viewpoint"], *_views(cfg))
        resolved = protocol.resolve(world)
        who = {"identity": served.identity, "versions": served.versions, "dataset": served.dataset,
               "python": str(ps.python), "policy": str(ps.policy)}  # fmt: skip

        def evaluate(cond, path, video_dir):
            return evaluate_runner(served.runner, world, cond.viewpoint["name"], path, resolved,
                                   video_dir=video_dir, progress=bool(cfg.progress))  # fmt: skip

        def done_before(old, path) -> bool:
            return resolved.same_trials(old, step, path.describe()) and _same_policy(old.get("served"), who)

        record = lambda cond: {  # noqa: E731
            **_condition_record(cond, str(ps.checkpoint), folder, world, step),
            "served": who,
        }
        results = _run_conditions(cfg, conditions, base, evaluate, record, done_before)
    _grid_report(results, world, base / "grid", protocol.n_trials)
    return results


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
            raise ValueError(f"{key}={value} with a served policy (policy_server.*): {why}")


def _same_policy(old: dict[str, Any] | None, new: dict[str, Any]) -> bool:
    """Do two records name the same served policy (its type and the digests of what it loads)?"""

    def key(who):
        ident = (who or {}).get("identity") or {}
        return {k: v for k, v in ident.items() if k == "type" or k.endswith("digest")}

    return old is not None and key(old) == key(new)


def _views(cfg: DictConfig) -> tuple[dict | None, dict | None]:
    """The grid and the ad-hoc view (what `parametric` stands for) of the eval config."""
    grid = to_dict(cfg.grid) if cfg.get("grid") else None
    adhoc = to_dict(cfg.viewpoint) if cfg.get("viewpoint") else None
    return grid, adhoc


def _run_conditions(cfg, conditions, base: Path, evaluate, record, done_before) -> dict[str, Any]:
    """Each condition evaluated (`evaluate(cond, path, video_dir)`), its record (`record(cond)`) added,
    written to <base>/<label>/metrics.json; one `done_before(old metrics, path)` is skipped."""
    from vil.sim.viewpoints import path_from_config

    results: dict[str, Any] = {}
    for cond in conditions:
        out, path = base / cond.label, path_from_config(cond.viewpoint)
        old = json.loads((out / "metrics.json").read_text()) if (out / "metrics.json").exists() else None
        if old is not None and not cfg.overwrite and done_before(old, path):
            print(f"{cond.label}: done before ({old['successes']}/{old['n']}), skipped")
            results[cond.label] = old
            continue
        res = _evaluate_condition(cond, lambda: evaluate(cond, path, out / "videos"))  # noqa: B023
        res.update(record(cond))
        _write_json(out / "metrics.json", res)
        if res.get("refused"):
            print(f"{cond.label}: refused ({res['refused']})")
        else:
            print(f"{res['experiment']} {res['task']} {cond.label}: {res['successes']}/{res['n']} success, "
                  f"stages {res['stage_rates']}")  # fmt: skip
        results[cond.label] = res
    return results


def _check_adhoc_view(cfg: DictConfig) -> None:
    """`viewpoint.*` on the command line sets the ad-hoc view, which only `parametric` evaluates."""
    from vil.evaluate.conditions import PARAMETRIC

    if (set_by := _viewpoint_overrides()) and PARAMETRIC not in [str(v) for v in cfg.viewpoints]:
        raise ValueError(
            f"{set_by} set the ad-hoc view, which only the condition {PARAMETRIC!r} evaluates, but "
            f"viewpoints={list(cfg.viewpoints)} does not list it: add it (viewpoints=[{PARAMETRIC}]) or drop them"
        )


def _tag(cfg: DictConfig) -> str | None:
    tag = cfg.get("tag")
    if tag is not None and (not str(tag) or "/" in str(tag) or str(tag).startswith(".")):
        raise ValueError(f"tag={tag!r}: a plain folder name (e.g. steps700), or null for eval/ itself")
    return None if tag is None else str(tag)


def _evaluate_condition(cond, evaluate) -> dict[str, Any]:
    """One condition's rollouts (`evaluate()`); a grid point from which the scene cannot be seen is
    recorded as refused, not evaluated (any other condition's refusal is an error)."""
    from vil.sim.env import ViewpointError

    try:
        return evaluate()
    except ViewpointError as e:
        if cond.group != "grid":
            raise
        return {"refused": str(e), "n": 0, "successes": 0, "success_rate": None, "protocol": {}}


def _condition_record(cond, ck: str, run_dir: Path, run_cfg: dict[str, Any], ckpt_step) -> dict[str, Any]:
    """What a condition's metrics.json says about where its numbers come from."""
    from vil.runtime import provenance

    return {
        "condition": cond.label,
        "group": cond.group,
        "grid": {"axis": cond.axis, "offset": cond.offset} if cond.group == "grid" else None,
        "viewpoint_config": cond.viewpoint,  # as configured; the resolved pose: viewpoint_path
        "checkpoint": ck,
        "run_dir": str(run_dir),
        "weights": run_cfg.get("weights"),
        "experiment": run_cfg.get("experiment_name"),
        "task": run_cfg["task"]["name"],
        "train_seed": run_cfg.get("seed"),
        "checkpoint_step": ckpt_step,
        "provenance": provenance(),  # git commit + dirty, versions, device of this evaluation
    }


def _grid_report(results: dict[str, Any], run_cfg: dict[str, Any], gdir: Path, n: int) -> None:
    """With grid points among the results: eval/grid/summary.json, grid.png and the console line."""
    from vil.evaluate.conditions import grid_summary

    grid = {
        k: v for k, v in results.items() if v.get("group") == "grid" and v.get("success_rate") is not None
    }
    if not grid:
        return
    summary = grid_summary(grid)
    summary.update(experiment=run_cfg.get("experiment_name"), task=run_cfg["task"]["name"], n_trials=n)
    _write_json(gdir / "summary.json", summary)
    from vil.plots import plot_grid

    plot_grid({f"{summary['experiment']} seed{run_cfg.get('seed')}": (summary, grid)}, gdir / "grid.png")

    def side(v):
        return "never (within the grid)" if v is None else f"{v:+g} deg"

    print(
        f"grid: AUC {summary.get('auc', float('nan')):.3f}; azimuth offset where success first falls below "
        f"50 %: negative side {side(summary['first_below_negative'])}, positive side "
        f"{side(summary['first_below_positive'])}"
    )


@hydra_entry("eval")
def main(cfg: DictConfig) -> None:
    run_eval(cfg)


if __name__ == "__main__":
    main()
