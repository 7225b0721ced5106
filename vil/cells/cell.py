"""`run_cell(cfg)`, one cell of `vil sweep -m +sweep=table1 ...`: trained, evaluated, then recorded.
The cell trains (vil.training.fit), evaluates every condition (vil.evaluate.job) and writes
`result.json` (status done or failed, the cell's identity, train and eval summaries, wall time, or the
error) into a folder named by the swept keys and the method's identity (`vil.core.config.cell_dirname`).
Rerunning the sweep skips cells done with the same evaluation protocol and training configuration
(`config_fingerprint`; another one moves the old cell to `<sweep>/_superseded/` and retrains), resumes
interrupted training and retries failed cells; a failing cell records its error and returns normally, so
the launcher goes on. Tasks listed in `sweep.horizons` are also evaluated at those lengths
(`<cell>/eval/steps<N>/`), a done cell's from its final policy. User guide: docs/sweeps.md."""

from __future__ import annotations

import contextlib
import time
import traceback
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from vil.core.config import to_dict
from vil.core.io import atomic_write_json, read_json
from vil.evaluate.protocol import EvalProtocol

__all__ = ["run_cell", "RESULT"]

RESULT = "result.json"
SUMMARY_KEYS = (
    "n",
    "successes",
    "success_rate",
    "wilson95",
    "stage_rates",
    "mean_max_reward",
    "wall_seconds",
    "grid",  # {axis, offset} of a viewpoint-grid point, else None
)


def _summary(res: dict[str, Any]) -> dict[str, Any]:
    """One condition's record in result.json: the counts, plus each trial's outcome in evaluation-seed
    order (`outcomes`, with the `seeds` range) so two methods' trials can be paired (vil.evaluate.stats)."""
    out = {m: res.get(m) for m in SUMMARY_KEYS}
    if res.get("episodes") is not None:
        out["outcomes"] = [int(bool(e["success"])) for e in sorted(res["episodes"], key=lambda e: e["seed"])]
        out["seeds"] = (res.get("protocol") or {}).get("seeds")
    return out


def _identity(cfg: DictConfig) -> dict[str, Any]:
    overrides: list[str] = []
    try:
        from hydra.core.hydra_config import HydraConfig

        overrides = list(HydraConfig.get().overrides.task)
    except ValueError:  # not inside a Hydra job (called as a function)
        pass
    mechanism = cfg.get("mechanism") or {}
    return {
        "experiment": str(cfg.experiment_name),
        # a robustness mechanism overlay changes the method: `act+plucker` is its own table row
        "mechanism": str(mechanism.get("name", "none")),
        "method": f"{cfg.experiment_name}{mechanism.get('tag', '')}",
        "task": str(cfg.task.name),
        "seed": int(cfg.seed),
        "preset": str(cfg.get("preset_name", "?")),
        "overrides": overrides,
    }


def _eval_protocol(cfg: DictConfig) -> EvalProtocol:
    """The cell's evaluation protocol, from its sweep section (`conditions`, `n_trials`, `eval_seed`,
    `max_steps`, `videos`); a policy without an exocentric camera is evaluated on the first condition
    only (other views are the same input: n/a)."""
    p = EvalProtocol.from_config(to_dict(cfg.sweep))
    if cfg.encoder.get("exocentric") is None:
        p = p.with_(conditions=p.conditions[:1])
    return p


_WATCHED: list[bool] = []  # one watcher per worker process, however many cells it runs


def _end_with_launcher() -> None:
    """In a joblib (loky) worker: end when the sweep's launching process dies. Killing a sweep's parent
    otherwise leaves its loky workers training on (seen: they needed a SIGKILL each)."""
    import multiprocessing as mp
    import os

    if mp.current_process().name.startswith("LokyProcess") and not _WATCHED:
        from vil.core.runtime import watch_parent

        watch_parent(os.getppid())
        _WATCHED.append(True)


def _training_identity(cfg: DictConfig) -> tuple[str | None, str | None, str | None]:
    """(fingerprint, recipe, why not known) of the training this cell's config asks for."""
    from vil.training.runs import resolve_run

    try:
        resolved, _, _ = resolve_run(cfg)
    except Exception as e:  # e.g. its data are not there: the cell's own run says the rest
        return None, None, f"{type(e).__name__}: {e}"
    return resolved["config_fingerprint"], resolved["recipe"], None


def run_cell(cfg: DictConfig) -> dict[str, Any]:
    """Train (resuming), evaluate every condition, record result.json; skip a cell done before with
    the same evaluation protocol and training configuration; never raise (a failed cell says why)."""
    from vil.core.config import job_progress, set_verbosity
    from vil.core.runtime import slurm_job_id
    from vil.evaluate.job import run_eval
    from vil.training.fit import train
    from vil.training.runs import run_fingerprint, supersede

    _end_with_launcher()
    set_verbosity(bool(cfg.get("verbose", False)))
    cell = Path(cfg.run_dir)
    cell.mkdir(parents=True, exist_ok=True)
    ident, eval_protocol = _identity(cfg), _eval_protocol(cfg)
    protocol = eval_protocol.sweep_record()  # result.json's: a done cell is skipped only under the same
    fingerprint, recipe, unknown = _training_identity(cfg)
    f = cell / RESULT
    old: dict[str, Any] = read_json(f) if f.exists() else {}
    trained_as = old.get("config_fingerprint") or run_fingerprint(cell)
    if old.get("status") == "done" and old.get("protocol") == protocol:
        if fingerprint is not None and trained_as == fingerprint:
            print(f"{job_progress()}cell {cell.name}: done before, skipped")
            return _add_horizons(cfg, cell, eval_protocol, old)
        if fingerprint is None:
            print(
                f"{job_progress()}cell {cell.name}: done before, skipped (training config not checked: {unknown})"
            )
            return _add_horizons(cfg, cell, eval_protocol, old)
    if fingerprint is not None and trained_as not in (None, fingerprint):
        # another training config (a changed budget, lr, ...): retrained, the old cell kept aside
        supersede(cell, fingerprint)
        old = {}
    t0 = time.perf_counter()
    result: dict[str, Any] = {
        "status": "running",
        **ident,
        "protocol": protocol,
        "config_fingerprint": fingerprint,
        "recipe": recipe,
        "slurm_job_id": slurm_job_id(),  # None off SLURM; the job's log: <sweep>/.submitit/<id>_0_log.*
    }
    quiet = not bool(cfg.get("verbose", False))
    log_file = cell / "cell.log"  # what train and eval print goes here (verbose=true: to the console)
    try:
        with _captured(log_file, quiet):
            train_metrics = train(cfg)
        if train_metrics.get("rank", 0) != 0:  # DDP under SLURM: every task trains, rank 0 evaluates
            return train_metrics
        ecfg = _eval_config(cfg, cell, eval_protocol)
        with _captured(log_file, quiet):
            evals = run_eval(ecfg)
            at = {str(h): {k: _summary(v) for k, v in run_eval(_horizon(ecfg, h)).items()}
                  for h in _horizons(cfg)}  # fmt: skip
        result.update(_done_record(cell, train_metrics, evals, fingerprint, recipe))
        if at:
            result["eval_at"] = at
    except Exception as e:  # the cell fails, the sweep goes on
        result.update(status="failed", error=f"{type(e).__name__}: {e}", traceback=traceback.format_exc())
        print(f"{job_progress()}cell {cell.name} FAILED: {result['error']} (log: {log_file})")
    result["attempts"] = int(old.get("attempts", 0)) + 1
    result["wall_seconds"] = time.perf_counter() - t0 + float(old.get("wall_seconds", 0.0))  # all attempts
    atomic_write_json(f, result)
    if result["status"] == "done":
        views = ", ".join(f"{k} {v.get('successes')}/{v.get('n')}" for k, v in result["eval"].items())
        print(f"{job_progress()}cell {cell.name}: done in {result['wall_seconds'] / 60:.1f} min: {views}")
    return result


def _horizons(cfg: DictConfig) -> list[int]:
    """The extra episode lengths this cell's task is also evaluated at (`sweep.horizons`, per task:
    the authors evaluate insertion for 700 steps where the table's figure is at the task's eval_len)."""
    per_task = to_dict(cfg.sweep.get("horizons") or {})
    hs = per_task.get(str(cfg.task.name)) or []
    bad = [h for h in hs if not (isinstance(h, int) and h > 0)]
    if bad:
        raise ValueError(f"sweep.horizons.{cfg.task.name}={hs}: episode lengths are positive integers")
    return [int(h) for h in hs]


def _horizon(ecfg: DictConfig, steps: int) -> DictConfig:
    """The evaluation config at another episode length, its results under eval/steps<N>/."""
    return OmegaConf.merge(ecfg, {"max_steps": int(steps), "tag": f"steps{int(steps)}"})


def _add_horizons(cfg: DictConfig, cell: Path, p: EvalProtocol, done: dict[str, Any]) -> dict[str, Any]:
    """A done cell evaluated at the horizons it lacks (no training: its final policy), recorded in its
    result.json (`eval_at`); the cell as it was where it lacks none."""
    from vil.evaluate.job import run_eval

    have = done.get("eval_at") or {}
    todo = [h for h in _horizons(cfg) if str(h) not in have]
    if not todo:
        return done
    ecfg = _eval_config(cfg, cell, p)
    with _captured(cell / "cell.log", not bool(cfg.get("verbose", False))):
        at = {str(h): {k: _summary(v) for k, v in run_eval(_horizon(ecfg, h)).items()} for h in todo}
    done = {**done, "eval_at": {**have, **at}}
    atomic_write_json(cell / RESULT, done)
    return done


TRAIN_KEYS = (
    "global_step",
    "fit_seconds",
    "fit_seconds_all_attempts",
    "fit_attempts",
    "setup_seconds",
    "samples_per_second",
    "n_parameters",
    "n_trainable",
)


def train_seconds(train: dict[str, Any]) -> float:
    """A cell's training time from its record's `train` block: every attempt's where recorded (cells
    trained before the fit clock existed have their last attempt's only)."""
    return float(train.get("fit_seconds_all_attempts") or train.get("fit_seconds") or 0.0)


def _done_record(cell: Path, train_metrics: dict[str, Any], evals: dict[str, Any], fingerprint, recipe):
    """A finished cell's result.json fields: its training summary, budget, weights and evaluations."""
    from vil.training.runs import feature_stats_version

    run = OmegaConf.to_container(OmegaConf.load(cell / "config.yaml"))
    return dict(
        status="done",
        train={k: train_metrics.get(k) for k in TRAIN_KEYS},
        weights=train_metrics.get("weights"),
        precision=train_metrics.get("precision"),
        device=train_metrics.get("device"),
        image_hw=[run["data"]["height"], run["data"]["width"]],
        max_steps=run["trainer"]["max_steps_resolved"],
        lr=run["policy"]["optimizer"].get("lr"),
        batch_size=run["trainer"].get("batch_size"),
        train_recipe=(run.get("train_recipe") or {}).get("name", "none"),
        feature_stats_version=feature_stats_version(run),
        eval={k: _summary(v) for k, v in evals.items()},
        config_fingerprint=train_metrics.get("config_fingerprint", fingerprint),
        recipe=train_metrics.get("recipe", recipe),
        finished_at=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        provenance={k: train_metrics.get(k) for k in ("device", "versions", "git")},
    )


def _eval_config(cfg: DictConfig, cell: Path, p: EvalProtocol) -> DictConfig:
    """vil.eval's own config (conf/eval.yaml, composed) with the cell's protocol and run-time knobs."""
    from vil.core.config import compose

    return OmegaConf.merge(
        compose("eval"),
        {
            "run_dir": str(cell),
            "viewpoints": list(p.conditions),
            "n_trials": p.n_trials,
            "seed": p.seed,
            "max_steps": p.max_steps,
            "videos": p.videos,
            **({"grid": to_dict(cfg.sweep.grid)} if cfg.sweep.get("grid") else {}),  # else eval.yaml's
            "threads": int(cfg.threads),
            "progress": bool(cfg.trainer.progress),
            "workers": int(cfg.sweep.get("eval_workers", 0)),
            "verbose": bool(cfg.get("verbose", False)),
        },
    )


@contextlib.contextmanager
def _captured(log_file: Path, quiet: bool):
    """quiet: the cell's own prints go to its log file, so the console holds one line per cell."""
    if not quiet:
        yield
        return
    with open(log_file, "a") as fh, contextlib.redirect_stdout(fh):
        yield
