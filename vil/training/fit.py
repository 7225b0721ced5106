"""`train(cfg)`, the work of `vil train experiment=vil task=transfer_cube seed=0` (vil.cli.train): trains a policy on a recorded dataset and writes a self-contained run folder:
    config.yaml (resolved), policy.pt (config + state dict incl. normaliser and feature statistics;
    frozen trunks as a digest only, see vil/models/frozen.py),
    normalizer.json, checkpoints/{last,best}.ckpt, logs/metrics.csv, metrics.json
Rerunning the same command resumes an interrupted run from its last checkpoint (`resume=true`), and
ends with the weights an uninterrupted run has, bit for bit: the batch stream continues at the
checkpoint's step (vil/training/datamodule.py) and the training steps' random stream (global RNG states,
kept between steps and saved in the checkpoint) continues where it stopped (vil/models/lit.py). A
non-finite loss or weights stop the run: metrics.json says `failed` and why, no policy.pt is written
and checkpoints/last.ckpt keeps the last finite weights. A folder holding a run of another
configuration is moved aside first (vil.training.runs.supersede). Policies load with
`vil.models.policy_io.load_policy` (files read with `torch.load(weights_only=True)`).
A sweep cell (train, then evaluate) is vil.cells.cell.
"""

from __future__ import annotations

import logging
import os
import sys
import time
import warnings
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from vil.core.config import to_dict
from vil.core.io import atomic_torch_save, atomic_write_json, atomic_write_text, read_json
from vil.core.runtime import provenance, slurm_job_id
from vil.core.validate import startup
from vil.models.policy_io import build_policy
from vil.training.runs import finished, resolve_run, supersede

__all__ = ["train"]

log = logging.getLogger(__name__)


def train(cfg: DictConfig) -> dict[str, Any]:
    """Plain function behind the CLI; returns the run's metrics. A linear sequence of steps: each
    mechanism's own set-up (a pretrained trunk's file, an aligned copy of the data, the extra views of
    multi-view data) is supplied by that mechanism's module."""
    startup(cfg, "train")
    _check_inputs(cfg)
    run_dir = Path(cfg.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    _seed(cfg)
    resolved, info, caps = resolve_run(cfg)
    if (previous := _done_before(cfg, run_dir, resolved)) is not None:
        return previous
    policy, normalizer = build_policy(resolved, info.state_dim, info.action_dim)
    info = aligned_dataset(cfg, info, resolved)
    dm = _data_module(cfg, info, policy, normalizer, caps)
    t_setup = time.perf_counter()
    dm.setup("fit")
    setup_s = time.perf_counter() - t_setup
    max_steps = _record_config(cfg, run_dir, resolved, dm)
    lit = _lightning_module(cfg, policy, normalizer, dm, max_steps)
    trainer = _trainer(cfg, run_dir, resolved["trainer"]["precision"], dm, max_steps)
    fit_s, ckpt_path, start = _fit(cfg, trainer, lit, dm, run_dir, resolved["config_fingerprint"])
    return _write_results(cfg, run_dir, resolved, caps, trainer, lit, policy, normalizer, dm,
                          fit_s, setup_s, ckpt_path, start)  # fmt: skip


def _check_inputs(cfg: DictConfig) -> None:
    """What must exist before anything is built: the task, and a mechanism's pretrained trunk file."""
    from vil.sim import get_task
    from vil.training.trunk_pretraining import check_pretrained_trunk

    if cfg.task.get("sim", True):
        get_task(cfg.task.name)  # a simulated task must exist (real data, e.g. handheld, need not)
    check_pretrained_trunk(cfg)


def _seed(cfg: DictConfig) -> None:
    import lightning as L
    import torch

    torch.set_num_threads(int(cfg.threads))
    L.seed_everything(int(cfg.seed), workers=True, verbose=False)


def _done_before(cfg: DictConfig, run_dir: Path, resolved: dict[str, Any]) -> dict[str, Any] | None:
    """The metrics of this very run finished before (resume=true), else None; a run of another
    configuration in this folder is moved aside, never resumed."""
    if not cfg.resume:
        return None
    fingerprint = resolved["config_fingerprint"]
    if (previous := finished(run_dir, fingerprint)) is not None:
        log.info("%s: finished before with this configuration (step %s), not retrained", run_dir,
                 previous["global_step"])  # fmt: skip
        return previous
    supersede(run_dir, fingerprint)
    return None


def aligned_dataset(cfg: DictConfig, info, resolved: dict[str, Any]):
    """The dataset as the policy sees it: with `preprocess` active, its aligned copy (vil.align)."""
    from vil.align.preprocess import aligned_dataset as align

    return align(to_dict(cfg.get("preprocess")) or {}, info, list(cfg.task.egocentric), resolved,
                 progress=bool(cfg.trainer.progress))  # fmt: skip


def _data_module(cfg: DictConfig, info, policy, normalizer, caps):
    from vil.data.multiview import training_slots
    from vil.models.augment import is_active as augment_active
    from vil.training.datamodule import EpisodeDataModule

    enc, tr, ld = policy.encoder, cfg.trainer, cfg.loader
    slots, val_slots = training_slots(
        to_dict(cfg.data), to_dict(cfg.viewpoint), enc.cameras, enc.exocentric, ld.get("val_exocentric")
    )
    return EpisodeDataModule(
        info,
        slots,
        int(policy.chunk_size),
        normalizer,
        {c: enc.backbone_for(c) for c in enc.cameras},
        batch_size=int(tr.batch_size),
        steps_per_epoch=int(tr.steps_per_epoch),
        epoch_mode=str(tr.epoch_mode),
        train_split=float(ld.train_split),
        split_seed=int(ld.split_seed),
        val_slots=val_slots,
        val_frames_per_episode=int(ld.val_frames_per_episode),
        # augmented slots need live frames: augmentation turns the frozen-feature cache off
        cache_features=bool(ld.cache_features) and not augment_active(cfg.policy.get("augment")),
        feature_stat_frames=int(ld.feature_stat_frames),
        pose_slots=enc.pose_slots,
        seed=int(cfg.seed),
        progress=bool(tr.progress),
        num_workers=int(ld.workers),
        device=_feature_device(caps),
        feature_batch=int(ld.feature_batch),
        frame_source=str(ld.frame_source),
        skip_bad_episodes=bool(ld.skip_bad_episodes),
        feature_stats=dict(enc.stats),
    )


def _record_config(cfg: DictConfig, run_dir: Path, resolved: dict[str, Any], dm) -> int:
    """The step budget, and config.yaml with what the data module decided (feature kinds, split)."""
    tr = cfg.trainer
    max_steps = int(tr.max_steps)
    if tr.epoch_mode == "episodes" and tr.get("epochs"):
        max_steps = int(tr.epochs) * dm.steps_per_epoch
    resolved["trainer"]["max_steps_resolved"] = max_steps
    resolved["feature_kinds"] = dm.kinds()
    resolved["split"] = {"train": dm.train_eps, "val": dm.val_eps, "val_cameras": dm.val_slots}
    if _global_rank() == 0:  # DDP: every process composes the same config; one writes it
        atomic_write_text(run_dir / "config.yaml", OmegaConf.to_yaml(OmegaConf.create(resolved)))
    return max_steps


def _lightning_module(cfg: DictConfig, policy, normalizer, dm, max_steps: int):
    from hydra.utils import instantiate

    from vil.models.lit import LitPolicy

    lit = LitPolicy(
        policy,
        normalizer,
        instantiate(cfg.policy.optimizer),
        float(cfg.policy.lr_backbone),
        dm.kinds(),
        warmup_steps=int(cfg.policy.warmup_steps),
        ema_power=cfg.policy.get("ema_power"),
        lr_schedule=str(cfg.policy.get("lr_schedule", "constant")),
        total_steps=max_steps,
        augment=to_dict(cfg.policy.augment) if cfg.policy.get("augment") else None,
        seed=int(cfg.seed),
    )
    if cfg.trainer.get("compile"):
        policy.compile()  # in place: parameter names (and so checkpoints) are unchanged
    return lit


def _trainer(cfg: DictConfig, run_dir: Path, precision: str, dm, max_steps: int):
    import lightning as L
    from lightning.pytorch.callbacks import ModelCheckpoint

    from vil.models.lit import FitClock

    tr = cfg.trainer
    ckpt_dir = run_dir / "checkpoints"
    callbacks = [
        ModelCheckpoint(dirpath=ckpt_dir, filename="last", every_n_train_steps=int(tr.ckpt_every),
                        save_last=False, save_top_k=1, monitor="step", mode="max",
                        enable_version_counter=False),
        ModelCheckpoint(dirpath=ckpt_dir, filename="best", monitor="val/l1", mode="min", save_top_k=1,
                        enable_version_counter=False),
        FitClock(),  # training seconds over every attempt, kept in each checkpoint
    ]  # fmt: skip
    _check_launch(tr)
    return L.Trainer(
        max_steps=max_steps,
        accelerator=str(tr.accelerator),
        devices=tr.get("devices", 1),
        num_nodes=int(tr.get("num_nodes", 1)),
        strategy=str(tr.get("strategy", "auto")),
        precision=precision,
        gradient_clip_val=None if tr.get("gradient_clip_val") is None else float(tr.gradient_clip_val),
        logger=_logger(cfg),
        callbacks=callbacks,
        val_check_interval=int(dm.steps_per_epoch) if tr.epoch_mode == "steps" else None,
        check_val_every_n_epoch=None if tr.epoch_mode == "steps" else 1,
        enable_progress_bar=bool(tr.progress),
        enable_model_summary=False,
        use_distributed_sampler=False,  # DDP: the sampler slices each global batch itself (same batches)
        log_every_n_steps=10,
        num_sanity_val_steps=0,
        default_root_dir=str(run_dir),
    )


def _fit(cfg: DictConfig, trainer, lit, dm, run_dir: Path, fingerprint: str) -> tuple[float, str | None, int]:
    """Train from the last checkpoint (if resuming) to the end; (seconds, resumed from, start step)."""
    from vil.models.lit import NonFiniteTrainingError

    ckpt_dir = run_dir / "checkpoints"
    last = ckpt_dir / "last.ckpt"
    ckpt_path = str(last) if cfg.resume and last.exists() else None
    start = _start_step(ckpt_path)  # before fit: training overwrites last.ckpt
    t0 = time.perf_counter()
    ok = False
    try:
        with warnings.catch_warnings():  # the data module resumes its batch stream mid-epoch itself
            warnings.filterwarnings("ignore", message=".*checkpoint that ended before the epoch ended.*")
            trainer.fit(lit, datamodule=dm, ckpt_path=ckpt_path)
        trainer.save_checkpoint(last)  # final state, also when max_steps is not a multiple of ckpt_every
        ok = True
    except NonFiniteTrainingError as e:  # no policy.pt; last.ckpt keeps the last finite weights
        if trainer.is_global_zero:
            _write_failed(run_dir, fingerprint, e, ckpt_dir)
        raise
    finally:
        _end_wandb_run(ok)
    return time.perf_counter() - t0, ckpt_path, start


def _end_wandb_run(ok: bool) -> None:
    """Finish the wandb run a WandbLogger opened: Lightning leaves it open, so the next cell of a sweep
    (same process) would log into this run, and its monitor would go on sampling until the process
    exits. Nothing to do when wandb was never imported."""
    wandb = sys.modules.get("wandb")
    if wandb is not None and getattr(wandb, "run", None) is not None:
        wandb.finish(exit_code=0 if ok else 1)


# what a run with nothing left to train keeps of its metrics.json
KEPT_TIMINGS = ("fit_seconds", "fit_seconds_all_attempts", "fit_attempts")


def _write_results(cfg, run_dir, resolved, caps, trainer, lit, policy, normalizer, dm, fit_s, setup_s,
                   ckpt_path, start) -> dict[str, Any]:  # fmt: skip
    """policy.pt, normalizer.json and metrics.json (rank 0 only)."""
    from vil.models.frozen import frozen_keys, strip_frozen

    in_sync = _ranks_in_sync(policy, trainer.world_size)
    eval_state = lit.eval_state_dict()
    if not trainer.is_global_zero:  # DDP: rank 0 writes the run's files
        return {"status": "done", "global_step": trainer.global_step, "rank": trainer.global_rank}
    state, frozen = strip_frozen(eval_state, frozen_keys(policy))
    atomic_torch_save(
        {
            "config": resolved,
            "state_dict": state,
            "frozen": frozen,
            "normalizer": normalizer.state_dict(),
            "global_step": trainer.global_step,
        },
        run_dir / "policy.pt",
    )
    normalizer.to_json(run_dir / "normalizer.json")
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items()}
    old = read_json(run_dir / "metrics.json") if (run_dir / "metrics.json").exists() else {}
    out = {
        "status": "done",
        "config_fingerprint": resolved["config_fingerprint"],
        "recipe": resolved["recipe"],
        "global_step": trainer.global_step,
        "resumed_from": ckpt_path,
        "fit_seconds": fit_s,
        **_clock(trainer),
        "setup_seconds": setup_s,
        "samples_per_second": (trainer.global_step - start) * int(cfg.trainer.batch_size) / max(fit_s, 1e-9),
        "world_size": trainer.world_size,
        **_launch(trainer),
        "skipped_episodes": list(dm.skipped_episodes),
        **({"ddp_weights_in_sync": in_sync} if trainer.world_size > 1 else {}),
        "weights": resolved["weights"],
        "precision": resolved["trainer"]["precision"],
        "precision_reason": resolved["runtime"]["precision_reason"],
        **provenance(caps),
        "n_parameters": sum(p.numel() for p in policy.parameters()),
        "n_trainable": sum(p.numel() for p in policy.parameters() if p.requires_grad),
        **metrics,
    }
    if trainer.global_step == start and old:  # nothing left to train: keep the real throughput figures
        out.update({k: old[k] for k in (*KEPT_TIMINGS, "samples_per_second", "setup_seconds") if k in old})
    atomic_write_json(run_dir / "metrics.json", out)
    return out


def _clock(trainer) -> dict[str, Any]:
    """`fit_seconds_all_attempts` / `fit_attempts`: this run's training time with that of the attempts
    it resumed from (up to their last checkpoint; `fit_seconds` is this attempt's alone)."""
    from vil.models.lit import FitClock

    clock = next((c for c in trainer.callbacks if isinstance(c, FitClock)), None)
    return (
        {} if clock is None else {"fit_seconds_all_attempts": clock.seconds(), "fit_attempts": clock.attempts}
    )


def _launch(trainer) -> dict[str, Any]:
    """How the processes were started: the cluster environment Lightning detected (`SLURMEnvironment`
    inside a SLURM job step, e.g. srun under hydra/launcher=slurm*; `LightningEnvironment` off SLURM;
    a one-device strategy has none of its own, so the trainer's connector says) and the SLURM job."""
    env = getattr(trainer.strategy, "cluster_environment", None) or getattr(
        getattr(trainer, "_accelerator_connector", None), "cluster_environment", None
    )
    return {
        "cluster_environment": None if env is None else type(env).__name__,
        "slurm_job_id": slurm_job_id(),
    }


def _write_failed(run_dir: Path, fingerprint: str, err: Exception, ckpt_dir: Path) -> None:
    """metrics.json of a run stopped by a non-finite loss or weights: status failed and why."""
    last = ckpt_dir / "last.ckpt"
    out = {
        "status": "failed",
        "error": f"{type(err).__name__}: {err}",
        "failed_step": getattr(err, "step", None),
        "config_fingerprint": fingerprint,
        "last_checkpoint": str(last) if last.exists() else None,
        "last_checkpoint_step": _start_step(str(last)) if last.exists() else None,
    }
    log.error("%s: training FAILED: %s", run_dir, out["error"])
    atomic_write_json(run_dir / "metrics.json", out)


def _feature_device(caps) -> str:
    """Where the frozen trunks compute the feature caches and statistics: the training device (under
    DDP this process's GPU)."""
    if caps.kind == "cuda":
        return f"cuda:{int(os.environ.get('LOCAL_RANK', 0))}"
    return caps.kind


def _n_processes(tr) -> int:
    d = tr.get("devices", 1)
    n = len(d) if OmegaConf.is_list(d) or isinstance(d, list) else (int(d) if str(d).isdigit() else 1)
    return n * int(tr.get("num_nodes", 1))


def _check_launch(tr) -> None:
    """Several processes per run: Lightning starts the others by re-running this command, which a local
    Hydra multirun cannot take (each would start the whole sweep again); SLURM starts them itself."""
    if _n_processes(tr) <= 1 or "SLURM_NTASKS" in os.environ:
        return
    try:
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode

        multirun = HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN
    except ValueError:
        multirun = False
    if multirun:
        raise ValueError(
            f"trainer.devices={tr.get('devices')} x trainer.num_nodes={tr.get('num_nodes', 1)} in a local "
            "multirun: run each cell on its own (`python -m vil.train ... trainer.devices=N`), or sweep "
            "through hydra/launcher=slurm with hydra.launcher.tasks_per_node=N, which starts the processes"
        )


def _global_rank() -> int:
    """This process's rank before the Trainer exists (Lightning's launchers and SLURM set these)."""
    from lightning.pytorch.utilities.rank_zero import rank_zero_only

    return int(getattr(rank_zero_only, "rank", 0) or 0)


def _ranks_in_sync(policy, world_size: int) -> bool | None:
    """DDP: do all processes hold bit-identical weights? (all-gathered digests; None with one process)"""
    import torch

    if world_size <= 1 or not torch.distributed.is_initialized():
        return None
    import hashlib

    h = hashlib.sha1()
    for k, v in policy.state_dict().items():
        h.update(k.encode())
        h.update(v.detach().cpu().contiguous().view(torch.uint8).numpy().tobytes())
    digests: list[str | None] = [None] * world_size
    torch.distributed.all_gather_object(digests, h.hexdigest())
    return len(set(digests)) == 1


def _start_step(ckpt_path: str | None) -> int:
    if not ckpt_path:
        return 0
    import torch

    return int(torch.load(ckpt_path, map_location="cpu", weights_only=False).get("global_step", 0))


def _logger(cfg: DictConfig):
    from hydra.utils import instantiate

    lcfg = to_dict(cfg.logger)
    if "CSVLogger" in lcfg["_target_"] and not lcfg.get("version"):
        # one folder per attempt, so resuming an interrupted run never overwrites its earlier logs
        logs = Path(lcfg["save_dir"]) / lcfg.get("name", "logs")
        lcfg["version"] = f"attempt{len(list(logs.glob('attempt*'))) if logs.exists() else 0}"
    if "WandbLogger" in lcfg["_target_"] and lcfg.get("offline") is None:
        lcfg["offline"] = not _wandb_key_configured()
    return instantiate(lcfg)


def _wandb_key_configured() -> bool:
    """A key in the environment or in ~/.netrc (what `wandb login` writes), without prompting."""
    if os.environ.get("WANDB_API_KEY"):
        return True
    import netrc

    try:
        return netrc.netrc().authenticators("api.wandb.ai") is not None
    except (FileNotFoundError, netrc.NetrcParseError):
        return False
