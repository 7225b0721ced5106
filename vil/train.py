"""`python -m vil.train experiment=vil task=transfer_cube seed=0 [preset=quick]`

Trains a policy on a recorded dataset and writes a self-contained run folder:
    config.yaml (resolved), policy.pt (config + state dict incl. normaliser and feature statistics;
    frozen trunks as a digest only, see vil/models/frozen.py),
    normalizer.json, checkpoints/{last,best}.ckpt, logs/metrics.csv, metrics.json
Rerunning the same command resumes an interrupted run from its last checkpoint (`resume=true`), and
ends with the weights an uninterrupted run has, bit for bit: the batch stream continues at the
checkpoint's step (vil/data/datamodule.py) and the training steps' random stream (global RNG states,
kept between steps and saved in the checkpoint) continues where it stopped (vil/models/lit.py). A non-finite loss or weights stop the run: metrics.json says `failed` and why,
no policy.pt is written and checkpoints/last.ckpt keeps the last finite weights.
policy.pt and checkpoints hold tensors and plain data only: `load_policy` reads them with
`torch.load(weights_only=True)`; a file that needs unpickling loads only with `trust_pickle=True`.
"""

from __future__ import annotations

import json
import os
import re
import time
import warnings
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

from vil.config import to_dict, validate
from vil.data.collect import atomic_write_json, atomic_write_text
from vil.runtime import precision_for, provenance

__all__ = ["train", "build_policy", "load_policy", "load_blob", "UnsafeFileError"]


def _encoder_cfg(cfg: DictConfig) -> dict[str, Any]:
    enc = to_dict(cfg.encoder)
    for side in ("egocentric", "exocentric"):
        b = enc.get(side)
        if not b:
            continue
        if b.get("finetune"):  # trained even where a preset freezes every backbone (freeze_backbones)
            b["freeze"] = False
        elif cfg.get("freeze_backbones") is not None:
            b["freeze"] = bool(cfg.freeze_backbones)
        if b.get("weights") in ("random", "none", "null", ""):
            b["weights"] = None  # one spelling of random init (runs' fingerprints and caches agree)
    return enc


def build_policy(cfg: dict[str, Any], state_dim: int, action_dim: int):
    """Policy + normaliser from a resolved run config (what `load_policy` also uses)."""
    from vil.data.normalizer import Normalizer
    from vil.models.act import ACT
    from vil.models.encoder import build_encoder

    p = cfg["policy"]
    if p["name"] not in ("act", "diffusion"):
        raise ValueError(f"unknown policy {p['name']!r}; valid policies: ['act', 'diffusion']")
    encoder = build_encoder(
        cfg["encoder_resolved"],
        cfg["task"]["egocentric"],
        cfg["viewpoint"]["name"],
        p["hidden"],
        p.get("crop"),
        image_hw=(cfg["data"].get("height"), cfg["data"].get("width")) if cfg["data"].get("height") else None,
    )
    if p["name"] == "diffusion":
        from vil.models.diffusion import DiffusionPolicy

        policy = DiffusionPolicy(
            encoder,
            state_dim,
            action_dim,
            horizon=p["horizon"],
            action_stride=p["action_stride"],
            down_dims=tuple(p["down_dims"]),
            train_steps=p["train_steps"],
            inference_steps=p["inference_steps"],
        )
        return policy, Normalizer(state_dim, action_dim, mode="minmax")
    policy = ACT(
        encoder,
        state_dim,
        action_dim,
        chunk_size=p["chunk_size"],
        hidden=p["hidden"],
        ff=p["ff"],
        heads=p["heads"],
        n_encoder_layers=p["n_encoder_layers"],
        n_decoder_layers=p["n_decoder_layers"],
        n_vae_layers=p["n_vae_layers"],
        latent_dim=p["latent_dim"],
        dropout=p["dropout"],
        kl_weight=p["kl_weight"],
    )
    return policy, Normalizer(state_dim, action_dim)


def _describe_weights(enc: dict) -> str:
    parts = []
    for side in ("egocentric", "exocentric"):
        b = enc.get(side)
        if b:
            w = b.get("weights") or f"random-init(seed {b.get('init_seed', 0)})"
            parts.append(f"{side}={b['name']}:{w}:{'frozen' if b.get('freeze', True) else 'trained'}")
    return ", ".join(parts)


def train(cfg: DictConfig) -> dict[str, Any]:
    """Plain function behind the CLI; returns the run's metrics."""
    validate(cfg, "train")
    import lightning as L
    import torch
    from hydra.utils import instantiate
    from lightning.pytorch.callbacks import ModelCheckpoint

    from vil.data.datamodule import EpisodeDataModule
    from vil.models.lit import LitPolicy, NonFiniteTrainingError
    from vil.sim import get_task

    if cfg.task.get("sim", True):
        get_task(cfg.task.name)  # a simulated task must exist (real data, e.g. handheld, need not)
    weights = cfg.get("pretrain_weights")
    if weights and not Path(weights).exists():  # set only by the pretrain* mechanisms
        mech = (cfg.get("mechanism") or {}).get("name")
        raise FileNotFoundError(
            f"mechanism={mech}: pretrained weights {weights} do not exist; run `python -m vil.pretrain "
            f"mechanism={mech}` with the same paths first (it makes that file with the recipe the "
            "mechanism's `trunk` states), or set pretrain_weights=<file>"
        )
    if weights and cfg.get("trunk"):
        from vil.pretrain import check_trunk_file

        check_trunk_file(weights, to_dict(cfg.trunk), (cfg.get("mechanism") or {}).get("name"))
    torch.set_num_threads(int(cfg.threads))
    L.seed_everything(int(cfg.seed), workers=True, verbose=False)
    run_dir = Path(cfg.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    resolved, info, caps = resolve_run(cfg)
    tr = cfg.trainer
    precision, reason = resolved["trainer"]["precision"], resolved["runtime"]["precision_reason"]
    fingerprint = resolved["config_fingerprint"]
    previous = _finished(run_dir, fingerprint) if cfg.resume else None
    if previous is not None:
        print(
            f"{run_dir}: finished before with this configuration (step {previous['global_step']}), not retrained"
        )
        return previous
    if cfg.resume:  # a run of another configuration in this folder is moved aside, never resumed
        supersede(run_dir, fingerprint)

    policy, normalizer = build_policy(resolved, info.state_dim, info.action_dim)
    enc = policy.encoder
    info = _aligned(cfg, info, enc, resolved)
    slots: dict[str, Any] = {c: c for c in enc.cameras}
    val_slots = dict(slots)
    if cfg.data.get("train_views") and enc.exocentric:  # multi-view data: the slot samples every view
        from vil.data.multiview import camera_name, check_separation, extra_views

        extra = extra_views(to_dict(cfg.viewpoint), list(cfg.data.train_views))
        check_separation(
            {enc.exocentric: to_dict(cfg.viewpoint), **extra},
            list(cfg.data.get("test_views") or ["symmetric", "novel"]),
            float(cfg.data.get("min_test_separation_deg", 15.0)),
        )
        slots[enc.exocentric] = [enc.exocentric, *(camera_name(v) for v in cfg.data.train_views)]
    if cfg.data.get("val_exocentric") and enc.exocentric:
        val_slots[enc.exocentric] = str(cfg.data.val_exocentric)  # opt-in: the authors' leaky protocol
    backbones = {c: enc.backbone_for(c) for c in enc.cameras}
    dm = EpisodeDataModule(
        info,
        slots,
        int(policy.chunk_size),
        normalizer,
        backbones,
        batch_size=int(tr.batch_size),
        steps_per_epoch=int(tr.steps_per_epoch),
        epoch_mode=str(tr.epoch_mode),
        train_split=float(cfg.data.train_split),
        split_seed=int(cfg.data.split_seed),
        val_slots=val_slots,
        val_frames_per_episode=int(cfg.data.val_frames_per_episode),
        # augmented slots need live frames: augmentation turns the frozen-feature cache off
        cache_features=bool(cfg.data.cache_features) and not _augment_active(cfg),
        feature_stat_frames=int(cfg.data.get("feature_stat_frames", 512)),
        pose_slots=enc.pose_slots,
        seed=int(cfg.seed),
        progress=bool(tr.progress),
        num_workers=int(cfg.data.get("loader_workers", 0)),
        device=_feature_device(caps),
        feature_batch=int(cfg.data.get("feature_batch", 64)),
        frame_source=str(cfg.data.get("frame_source", "cache")),
        skip_bad_episodes=bool(cfg.data.get("skip_bad_episodes", False)),
    )
    t_setup = time.perf_counter()
    dm.setup("fit")
    setup_s = time.perf_counter() - t_setup
    max_steps = int(tr.max_steps)
    if tr.epoch_mode == "episodes" and tr.get("epochs"):
        max_steps = int(tr.epochs) * dm.steps_per_epoch
    resolved["trainer"]["max_steps_resolved"] = max_steps
    resolved["feature_kinds"] = dm.kinds()
    resolved["split"] = {"train": dm.train_eps, "val": dm.val_eps, "val_cameras": val_slots}
    if _global_rank() == 0:  # DDP: every process composes the same config; one writes it
        atomic_write_text(run_dir / "config.yaml", OmegaConf.to_yaml(OmegaConf.create(resolved)))

    optimizer = instantiate(cfg.policy.optimizer)
    lit = LitPolicy(
        policy,
        normalizer,
        optimizer,
        float(cfg.policy.lr_backbone),
        dm.kinds(),
        warmup_steps=int(cfg.policy.warmup_steps),
        ema_power=cfg.policy.get("ema_power"),
        lr_schedule=str(cfg.policy.get("lr_schedule", "constant")),
        total_steps=max_steps,
        augment=to_dict(cfg.policy.augment) if cfg.policy.get("augment") else None,
        seed=int(cfg.seed),
    )
    if tr.get("compile"):
        policy.compile()  # in place: parameter names (and so checkpoints) are unchanged
    ckpt_dir = run_dir / "checkpoints"
    callbacks = [
        ModelCheckpoint(
            dirpath=ckpt_dir,
            filename="last",
            every_n_train_steps=int(tr.ckpt_every),
            save_last=False,
            save_top_k=1,
            monitor="step",
            mode="max",
            enable_version_counter=False,
        ),
        ModelCheckpoint(
            dirpath=ckpt_dir,
            filename="best",
            monitor="val/l1",
            mode="min",
            save_top_k=1,
            enable_version_counter=False,
        ),
    ]
    logger = _logger(cfg)
    _check_launch(tr)
    trainer = L.Trainer(
        max_steps=max_steps,
        accelerator=str(tr.accelerator),
        devices=tr.get("devices", 1),
        num_nodes=int(tr.get("num_nodes", 1)),
        strategy=str(tr.get("strategy", "auto")),
        precision=precision,
        logger=logger,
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
    last = ckpt_dir / "last.ckpt"
    ckpt_path = str(last) if cfg.resume and last.exists() else None
    start = _start_step(ckpt_path)  # before fit: training overwrites last.ckpt
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():  # the data module resumes its batch stream mid-epoch itself
            warnings.filterwarnings("ignore", message=".*checkpoint that ended before the epoch ended.*")
            trainer.fit(lit, datamodule=dm, ckpt_path=ckpt_path)
        trainer.save_checkpoint(last)  # final state, also when max_steps is not a multiple of ckpt_every
    except NonFiniteTrainingError as e:  # no policy.pt; last.ckpt keeps the last finite weights
        if trainer.is_global_zero:
            _write_failed(run_dir, fingerprint, e, ckpt_dir)
        raise
    fit_s = time.perf_counter() - t0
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
    old = json.loads((run_dir / "metrics.json").read_text()) if (run_dir / "metrics.json").exists() else {}
    out = {
        "status": "done",
        "config_fingerprint": fingerprint,
        "recipe": resolved["recipe"],
        "global_step": trainer.global_step,
        "resumed_from": ckpt_path,
        "fit_seconds": fit_s,
        "setup_seconds": setup_s,
        "samples_per_second": (trainer.global_step - start) * int(tr.batch_size) / max(fit_s, 1e-9),
        "world_size": trainer.world_size,
        "skipped_episodes": list(dm.skipped_episodes),
        **({"ddp_weights_in_sync": in_sync} if trainer.world_size > 1 else {}),
        "weights": resolved["weights"],
        "precision": precision,
        "precision_reason": reason,
        **provenance(caps),
        "n_parameters": sum(p.numel() for p in policy.parameters()),
        "n_trainable": sum(p.numel() for p in policy.parameters() if p.requires_grad),
        **metrics,
    }
    if trainer.global_step == start and old:  # nothing left to train: keep the real throughput figures
        out.update({k: old[k] for k in ("fit_seconds", "samples_per_second", "setup_seconds") if k in old})
    atomic_write_json(run_dir / "metrics.json", out)
    return out


def resolve_run(cfg: DictConfig) -> tuple[dict[str, Any], Any, Any]:
    """The run's resolved config (what config.yaml records), its dataset and device.

    Holds `config_fingerprint` (what determines the trained weights) and `recipe` (the same without
    the seed: what the seeds of one table cell share)."""
    from vil.data.datamodule import load_dataset_info

    info = load_dataset_info(cfg.data.dir)
    resolved = to_dict(cfg)
    resolved["encoder_resolved"] = _encoder_cfg(cfg)
    resolved["weights"] = _describe_weights(resolved["encoder_resolved"])
    tr = cfg.trainer
    precision, reason, caps = precision_for(str(tr.precision), str(tr.accelerator))
    resolved["trainer"]["precision"] = precision  # what ran (and what the fingerprint hashes), not "auto"
    resolved["runtime"] = {
        "precision_requested": str(tr.precision),
        "precision_reason": reason,
        **provenance(caps),
    }
    resolved["dataset"] = {
        "dir": str(info.root),
        "state_dim": info.state_dim,
        "action_dim": info.action_dim,
        "action_spec": info.action_spec,
        "cameras": info.cameras,
    }
    resolved["config_fingerprint"] = _fingerprint(resolved)
    resolved["recipe"] = _fingerprint(
        {k: v for k, v in resolved.items() if k not in ("seed", "config_fingerprint")}
    )
    return resolved, info, caps


def run_fingerprint(run_dir: Path) -> str | None:
    """The fingerprint of the configuration a run folder holds (None: no run there, or too old to say)."""
    for name, key in (("config.yaml", "config_fingerprint"), ("metrics.json", "config_fingerprint")):
        f = Path(run_dir) / name
        if f.exists():
            d = (
                OmegaConf.to_container(OmegaConf.load(f))
                if name.endswith("yaml")
                else json.loads(f.read_text())
            )
            if d.get(key):
                return str(d[key])
    return None


SUPERSEDED = "_superseded"


def supersede(run_dir: Path, fingerprint: str) -> Path | None:
    """Move a run of another configuration out of `run_dir` (to `<parent>/_superseded/<name>@<its
    fingerprint>/`), so it is neither resumed from nor mixed with the new run. Returns where it went."""
    old = run_fingerprint(run_dir)
    if old is None or old == fingerprint:
        return None
    dest = run_dir.parent / SUPERSEDED / f"{run_dir.name}@{old}"
    n = 1
    while dest.exists():
        dest, n = run_dir.parent / SUPERSEDED / f"{run_dir.name}@{old}.{n}", n + 1
    dest.mkdir(parents=True)
    for item in list(run_dir.iterdir()):
        item.rename(dest / item.name)
    print(f"{run_dir}: held a run of another configuration ({old}, now {fingerprint}); moved to {dest}")
    return dest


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
    print(f"{run_dir}: training FAILED: {out['error']}")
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


def _augment_active(cfg: DictConfig) -> bool:
    a = cfg.policy.get("augment") or {}
    return bool(a.get("shift_px", 0)) or bool(a.get("color_jitter", 0))


def _aligned(cfg: DictConfig, info, enc, resolved: dict[str, Any]):
    """The dataset as the policy sees it: with `preprocess` active, its aligned copy (made once)."""
    from vil.align import is_active

    pre = to_dict(cfg.get("preprocess")) or {}
    if not is_active(pre):
        return info
    from vil.align.preprocess import preprocess_dataset
    from vil.data.datamodule import load_dataset_info

    which = pre.get("cameras", "exocentric")
    if which not in ("exocentric", "all"):
        raise ValueError(f"preprocess.cameras={which!r}; valid: ['all', 'exocentric']")
    cams = list(info.cameras) if which == "all" else [c for c in info.cameras if c not in cfg.task.egocentric]
    if not cams:
        raise ValueError(f"preprocess {pre['name']!r}: no exocentric camera in {info.cameras}")
    t0 = time.perf_counter()
    out = preprocess_dataset(info.root, pre, cams, progress=bool(cfg.trainer.progress))
    resolved["dataset"]["aligned_dir"] = str(out)
    resolved["dataset"]["aligned_cameras"] = cams
    resolved["dataset"]["align_seconds"] = time.perf_counter() - t0
    return load_dataset_info(out)


_VOLATILE = (
    "config_fingerprint",  # the hashes themselves (config.yaml records them)
    "recipe",
    "run_dir",
    "runtime",
    "threads",
    "verbose",
    "resume",
    "trainer.progress",
    "logger",
    "paths",
    "hydra",
    "sweep",
    "data.dir",
    "data.loader_workers",  # the batches are the same for any number of loader processes
    "data.frame_source",  # ... and whichever copy of the frames they are read from
    "policy.quick_budget",  # read by the preset into trainer.max_steps and the lr, which stay in the hash
    "data.feature_batch",
    "data.shrink",  # a collection setting
)


def _fingerprint(resolved: dict[str, Any]) -> str:
    """Hash of what determines the trained weights (not where they go, threads or progress bars)."""
    import hashlib

    d = json.loads(json.dumps(resolved, default=str))
    for k in _VOLATILE:
        head, _, tail = k.partition(".")
        if tail:
            d.get(head, {}).pop(tail, None)
        else:
            d.pop(head, None)
    d.get("dataset", {}).pop("dir", None)
    d.get("dataset", {}).pop("aligned_dir", None)
    # options added after runs existed, at their neutral value: such a run's weights are unchanged
    if d.get("data", {}).get("appearance") == "robot":
        d["data"].pop("appearance")
    neutral = {"devices": 1, "num_nodes": 1, "strategy": "auto", "compile": False}
    for k, v in neutral.items():  # how the steps are run, at the single-process default
        if d.get("trainer", {}).get(k, v) == v:
            d.get("trainer", {}).pop(k, None)
    if d.get("data", {}).get("skip_bad_episodes") is False:  # added later; off = every episode, as before
        d["data"].pop("skip_bad_episodes")
    if (d.get("preprocess") or {}).get("name", "none") == "none":
        d.pop("preprocess", None)
    if (d.get("mechanism") or {}).get("name", "none") == "none":
        d.pop("mechanism", None)
    if "trunk" in d:  # a pretrained trunk's recipe: neutral when it is the one its mechanism states
        from vil.pretrain import stated_trunk

        if d["trunk"] == stated_trunk(d.get("mechanism", {}).get("name", "")):
            d.pop("trunk")
    return hashlib.sha1(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def _finished(run_dir: Path, fingerprint: str) -> dict[str, Any] | None:
    f = run_dir / "metrics.json"
    if not (f.exists() and (run_dir / "policy.pt").exists()):
        return None
    m = json.loads(f.read_text())
    return m if m.get("status") == "done" and m.get("config_fingerprint") == fingerprint else None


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


def atomic_torch_save(obj: Any, path: Path) -> None:
    import torch

    tmp = path.with_name(path.name + f".partial-{os.getpid()}")
    torch.save(obj, tmp)
    os.replace(tmp, path)


class UnsafeFileError(ValueError):
    """A policy/checkpoint file holds more than tensors and plain containers: loading it needs pickle."""


def load_blob(path: str | Path, trust_pickle: bool = False) -> Any:
    """A torch file read onto the CPU without running code: `torch.load(weights_only=True)` admits
    tensors and plain containers/primitives only. A file that needs more (an old or foreign pickle)
    is refused unless `trust_pickle`, since unpickling it can run any code the file holds."""
    import pickle

    import torch

    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        if trust_pickle:
            return torch.load(path, map_location="cpu", weights_only=False)
        m = re.search(r"WeightsUnpickler error: ([^.\n]*)", str(e))
        detail = m.group(1).strip() if m else str(e).strip().splitlines()[0]
        raise UnsafeFileError(
            f"{path}: refused to load: it holds objects other than tensors and plain containers "
            f"({detail}), and unpickling such a file can run arbitrary code. Load it only if "
            "you trust where it came from: `trust_pickle=true` (python -m vil.eval ... trust_pickle=true; "
            "load_policy(..., trust_pickle=True))"
        ) from None


def load_policy(
    run_dir: str | Path, checkpoint: str = "final", device: str | None = None, trust_pickle: bool = False
):
    """(policy in eval mode, normaliser, run config) from a run folder alone.

    checkpoint: "final" (policy.pt), or the name of a Lightning checkpoint of the same run
    ("last", "best", or any other file in checkpoints/). device: where the policy and normaliser go
    (default: the CPU); files are always read onto the CPU first, so a GPU-trained run loads anywhere.
    Files are read with `torch.load(weights_only=True)` (no code runs); one that needs unpickling is
    refused (`UnsafeFileError`) unless `trust_pickle` (see `load_blob`)."""
    run_dir = Path(run_dir)
    f = run_dir / "policy.pt"
    if not f.is_file():
        raise FileNotFoundError(f"{run_dir}: no policy.pt (is this a finished vil.train run folder?)")
    blob = load_blob(f, trust_pickle)
    cfg = blob["config"]
    policy, norm = build_policy(cfg, cfg["dataset"]["state_dim"], cfg["dataset"]["action_dim"])
    from vil.models.frozen import fill_frozen, frozen_keys

    keys = frozen_keys(policy)
    if checkpoint == "final":
        policy.load_state_dict(fill_frozen(blob["state_dict"], policy.state_dict(), keys, blob.get("frozen")))
        norm.load_state_dict(blob["normalizer"])
    else:
        f = run_dir / "checkpoints" / (checkpoint if checkpoint.endswith(".ckpt") else f"{checkpoint}.ckpt")
        if not f.is_file():
            valid = ["final", *sorted(p.stem for p in (run_dir / "checkpoints").glob("*.ckpt"))]
            raise ValueError(f"unknown checkpoint {checkpoint!r} in {run_dir}; valid: {valid}")
        ck = load_blob(f, trust_pickle)
        # a checkpoint's frozen-trunk digest is over the LightningModule's names ("policy." + key)
        rebuilt = {f"policy.{k}": v for k, v in policy.state_dict().items()}
        sd = fill_frozen(ck["state_dict"], rebuilt, [f"policy.{k}" for k in keys], ck.get("frozen"))
        policy.load_state_dict({k[len("policy.") :]: v for k, v in sd.items() if k.startswith("policy.")})
        norm.load_state_dict(
            {k[len("normalizer.") :]: v for k, v in sd.items() if k.startswith("normalizer.")}
        )
        cfg = {**cfg, "checkpoint_step": int(ck.get("global_step", -1))}
    if device is not None:
        policy, norm = policy.to(device), norm.to(device)
    return policy.eval(), norm.eval(), cfg


@hydra.main(config_path="../conf", config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    if cfg.get("sweep"):  # a sweep cell (+sweep=table1): train, then evaluate, record the cell
        from vil.sweep import run_cell

        run_cell(cfg)
    else:
        train(cfg)


if __name__ == "__main__":
    main()
