"""`pretrain(cfg)`, the work of `vil pretrain`: in-domain self-supervised pretraining of an exocentric trunk.
Scripted episodes from seeds `render.seed_offset`.. (never evaluation seeds) give scene states, each
rendered by `render.views` random cameras that see the table and keep clear of every test view, for a
cross-view InfoNCE objective (two cameras on one state are positives). `mechanism=<m>` makes exactly the
file that `pretrain*` mechanism's policy reads, with the recipe its `trunk` states, and refuses a
`render.*` override beside it or an existing file of another recipe. The output, written atomically, is
the trunk's state dict in torchvision naming (`backbone.weights=<file>`) with `<file>.json` and
`<file>.png`; its renders and a checkpoint every `pretrain.checkpoint_every` steps stay beside it until
done, so an interrupted run resumes. The recipe and files: docs/configs.md (`mechanism`)."""

from __future__ import annotations

import json
import logging
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig

from vil.core.config import ensure_render_backend, stated_trunk, to_dict, trunk_file, trunk_mechanisms
from vil.core.io import atomic_savez, atomic_torch_save, atomic_write_json, read_json
from vil.core.validate import startup

__all__ = [
    "APPEARANCE",
    "random_views",
    "render_pairs",
    "pretrain",
    "stated_trunk",
    "recipe_of",
    "check_trunk_file",
    "check_pretrained_trunk",
    "trunk_mechanisms",
    "trunk_file",
]

log = logging.getLogger(__name__)

APPEARANCE = ("state", "view")  # what shares one draw of lighting + table colour (render.appearance)


def random_views(
    rng: np.random.Generator, n: int, cfg: dict[str, Any], test_views, min_sep: float
) -> list[dict]:
    """`n` viewpoint configs from the ranges in `cfg`, each ≥ `min_sep` deg from every test view."""
    from vil.data.multiview import check_separation

    out, tries = [], 0
    while len(out) < n:
        tries += 1
        if tries > 200 * n:
            raise ValueError(
                f"cannot sample {n} pretraining views {min_sep} deg away from {test_views}: widen the ranges"
            )
        vp = {
            "name": f"pre{len(out)}",
            "target": [
                float(v)
                for v in np.array([0.0, 0.6, 0.0]) + rng.uniform(-1, 1, 3) * np.array(cfg["target_jitter"])
            ],
            "azimuth": float(rng.uniform(*cfg["azimuth"])),
            "elevation": float(rng.uniform(*cfg["elevation"])),
            "distance": float(rng.uniform(*cfg["distance"])),
            "fovy": float(cfg.get("fovy", 78.0)),
            "roll": float(rng.uniform(-1, 1) * cfg.get("roll", 0.0)),
        }
        try:
            check_separation({vp["name"]: vp}, test_views, min_sep)
        except ValueError:
            continue
        out.append(vp)
    return out


def render_pairs(cfg: dict[str, Any], progress: bool = True) -> tuple[np.ndarray, list[dict]]:
    """(N, V, H, W, 3) uint8 renders of N scene states from V cameras each, and the cameras used."""
    from tqdm import tqdm

    from vil.sim import AlohaEnv, ViewpointError
    from vil.sim.scripted import ee_joint_trajectory
    from vil.sim.viewpoints import viewpoint_from_config

    r = cfg
    appearance = r.get("appearance", "state")  # runs recorded before the option drew per state
    if appearance not in APPEARANCE:
        raise ValueError(f"render.appearance={appearance!r}: valid choices are {', '.join(APPEARANCE)}")
    rng = np.random.default_rng(int(r["seed"]))
    env = AlohaEnv(r["task"], height=int(r["height"]), width=int(r["width"]), viewpoints={"pre": viewpoint_from_config(
        {"name": "pre", "position": [-0.2, 0.0, 0.6], "target": [0.0, 0.6, 0.0]})})  # fmt: skip
    ee = AlohaEnv(r["task"], control="ee")
    m = env.model
    table = [i for i in range(m.ngeom) if m.geom(i).name == "table"]
    light0 = (m.light_diffuse.copy(), m.light_pos.copy())
    rgba0 = m.geom_rgba[table].copy()
    states, cams = [], []

    def draw_appearance() -> None:
        m.light_diffuse[:] = light0[0] * rng.uniform(*r["light_scale"])
        m.light_pos[:] = light0[1] + rng.uniform(-1, 1, light0[1].shape) * r["light_jitter"]
        m.geom_rgba[table, :3] = np.clip(rgba0[:, :3] * rng.uniform(*r["table_scale"], size=3), 0, 1)

    try:
        for e in tqdm(range(int(r["episodes"])), desc="pretraining renders", disable=not progress):
            actions, pose, _ = ee_joint_trajectory(ee, int(r["seed_offset"]) + e, env.task.episode_len)
            env.reset(object_pose=pose)
            for t in range(len(actions)):
                if t % int(r["every"]) == 0:
                    if appearance == "state":
                        draw_appearance()
                    views = []
                    while len(views) < int(r["views"]):
                        vp_cfg = random_views(
                            rng, 1, r["cameras"], list(r["test_views"]), float(r["min_test_separation_deg"])
                        )[0]
                        try:
                            env.set_viewpoint("pre", viewpoint_from_config(vp_cfg))
                        except ViewpointError:
                            continue
                        if appearance == "view":
                            draw_appearance()
                        import mujoco

                        mujoco.mj_forward(m, env.data)
                        views.append(env.render(["pre"])["pre"])
                        cams.append(vp_cfg)
                    states.append(np.stack(views))
                env.step(actions[t])
    finally:
        m.light_diffuse[:], m.light_pos[:] = light0
        m.geom_rgba[table] = rgba0
        env.close()
        ee.close()
    return np.stack(states), cams


def nt_xent(z1, z2, temperature: float):
    import torch
    import torch.nn.functional as F

    z = F.normalize(torch.cat([z1, z2]), dim=1)
    n = z1.shape[0]
    sim = z @ z.T / temperature
    sim.fill_diagonal_(float("-inf"))
    target = torch.cat([torch.arange(n, 2 * n), torch.arange(n)])
    return F.cross_entropy(sim, target)


def recipe_of(c: dict[str, Any]) -> dict[str, Any]:
    """The trunk recipe (the keys of a mechanism's `trunk`) of a pretraining config."""
    r = c["render"]
    return {"backbone": c["backbone"], "seed": c["seed"], "episodes": r["episodes"],
            "appearance": r.get("appearance", "state")}  # fmt: skip


_WHERE = {
    "backbone": "backbone",
    "seed": "seed",
    "episodes": "render.episodes",
    "appearance": "render.appearance",
}


def _recipe_diff(want: dict[str, Any], made: dict[str, Any], name) -> str:
    """'<name(key)>=<wanted> (the file: <made>)' for each recipe key on which the two differ, or ''."""
    return ", ".join(
        f"{name(k)}={v!r} (the file: {made[k]!r})" for k, v in want.items() if k in made and made[k] != v
    )


def check_pretrained_trunk(cfg) -> None:
    """Before a policy trains on a pretrain* mechanism: its trunk file (`pretrain_weights`) exists and
    was made with the recipe the mechanism states. Nothing to check for other mechanisms."""
    weights = cfg.get("pretrain_weights")
    if not weights:
        return
    mech = (cfg.get("mechanism") or {}).get("name")
    if not Path(weights).exists():
        raise FileNotFoundError(
            f"mechanism={mech}: pretrained weights {weights} do not exist; run `python -m vil.pretrain "
            f"mechanism={mech}` with the same paths first (it makes that file with the recipe the "
            "mechanism's `trunk` states), or set pretrain_weights=<file>"
        )
    if cfg.get("trunk"):
        check_trunk_file(weights, to_dict(cfg.trunk), mech)


def check_trunk_file(weights: str | Path, trunk: dict[str, Any], mechanism: str) -> None:
    """Refuse a trunk file whose record (`<file>.json`, written by `pretrain`) says it was made with
    another recipe than `mechanism`'s `trunk`; a file without a record (made elsewhere) is trusted."""
    meta = Path(weights).with_suffix(".json")
    if not meta.exists():
        return
    if diff := _recipe_diff(trunk, recipe_of(read_json(meta)["config"]), "trunk.{}".format):
        raise ValueError(f"mechanism={mechanism}: {weights} was pretrained with another recipe: {diff}; "
                         "give pretrain_weights=<another file> and make it with `python -m vil.pretrain "
                         f"mechanism={mechanism}` and the same overrides")  # fmt: skip


def _check_recipe(c: dict[str, Any]) -> None:
    """`mechanism=<m>` must make the file with the recipe its config states (see the module doc)."""
    if "mechanism" not in c:
        return
    name = c["mechanism"].get("name")
    if "trunk" not in c:
        raise ValueError(f"mechanism={name!r} has no pretrained trunk; choose one of {trunk_mechanisms()}")
    t = c["trunk"]
    for k, v in recipe_of(c).items():
        if k in t and t[k] != v:
            raise ValueError(f"{_WHERE[k]}={v!r} disagrees with mechanism={name}'s trunk.{k}={t[k]!r} "
                             f"(the recipe of {c['out']}): override trunk.{k} instead, or drop mechanism= "
                             "and give out=<file>")  # fmt: skip


def pretrain(cfg: DictConfig) -> dict[str, Any]:
    """Self-supervised cross-view pretraining of a trunk on simulation renders (module doc); writes
    `out` (+ `.json` record, `.png` loss curve) and returns the record. Resumes an interrupted run
    from its renders and checkpoint, to the same weights."""
    startup(cfg, "pretrain")
    ensure_render_backend()
    import torch

    c = to_dict(cfg)
    _check_recipe(c)
    out = Path(c["out"])
    if (done := _done_before(c, out)) is not None:
        return done
    ckpt_path, renders_path = _work_files(out)
    if c.get("overwrite", False):
        for f in (ckpt_path, renders_path):
            f.unlink(missing_ok=True)
    torch.manual_seed(int(c["seed"]))
    torch.set_num_threads(int(c["threads"]))
    arch = c["backbone"]
    if arch not in ("resnet18", "resnet50"):
        raise ValueError(f"pretraining supports backbones ['resnet18', 'resnet50'], got {arch!r}")
    # what a resumed run must share with the interrupted one (how often it checkpoints may change)
    key = {"backbone": arch, "seed": c["seed"], "render": c["render"],
           "pretrain": {k: v for k, v in c["pretrain"].items() if k != "checkpoint_every"}}  # fmt: skip
    imgs, cams, render_s = _renders(c, key, renders_path, out)
    run = _Run(c, arch, imgs)
    start, train_s0 = run.resume(ckpt_path, key)
    t1 = time.perf_counter()
    run.train(start, ckpt_path, key, train_s0, t1)
    train_s = train_s0 + time.perf_counter() - t1
    meta = run.write(out, cams, render_s, train_s, start)
    for f in (ckpt_path, renders_path):  # the run is complete: its resume state is not needed any more
        f.unlink(missing_ok=True)
    print(f"{out}: {run.N} states x {run.V} views, loss {meta['loss_first10']:.3f} -> {meta['loss_last10']:.3f} "
          f"(chance {meta['chance_loss']:.3f}); renders {render_s:.0f} s, training {train_s:.0f} s")  # fmt: skip
    return meta


def _done_before(c: dict[str, Any], out: Path) -> dict[str, Any] | None:
    """The record of `out` made before with this recipe (None: make it); another recipe's file is refused."""
    if not out.exists() or c.get("overwrite", False):
        return None
    meta = read_json(out.with_suffix(".json")) if out.with_suffix(".json").exists() else {}
    if "config" in meta and (diff := _recipe_diff(recipe_of(c), recipe_of(meta["config"]), _WHERE.get)):
        raise ValueError(f"{out} exists with another recipe: {diff}; give out=<another file> "
                         "(with mechanism=: pretrain_weights=<it>) or overwrite=true")  # fmt: skip
    log.info("%s exists (pretrained before); overwrite=true redoes it", out)
    return meta


def _renders(c: dict[str, Any], key: dict[str, Any], renders_path: Path, out: Path):
    """(images (N, V, H, W, 3), cameras, render seconds): rendered, or read back from an interrupted run."""
    t0 = time.perf_counter()
    if renders_path.exists():  # an interrupted run rendered these already
        with np.load(renders_path, allow_pickle=False) as z:
            _check_resumable(json.loads(str(z["key"])), key, renders_path)
            return z["imgs"], json.loads(str(z["cams"])), float(z["render_s"])
    imgs, cams = render_pairs({**c["render"], "seed": c["seed"]}, progress=bool(c["progress"]))
    render_s = time.perf_counter() - t0
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_savez(renders_path, imgs=imgs, cams=json.dumps(cams), key=json.dumps(key), render_s=render_s)
    return imgs, cams, render_s


class _Run:
    """The trunk, its projection head, optimiser, schedule and sampling generator of one pretraining."""

    def __init__(self, c: dict[str, Any], arch: str, imgs: np.ndarray):
        import torch
        import torchvision
        from torch import nn

        from vil.models.augment import ImageAugment
        from vil.models.backbones import IMAGENET_MEAN, IMAGENET_STD

        self.c, self.arch, p = c, arch, c["pretrain"]
        net = getattr(torchvision.models, arch)(weights=None)
        self.trunk = nn.Sequential(*list(net.children())[:-2])
        self.names = [n for n, _ in net.named_children()][:-2]
        feat = 512 if arch == "resnet18" else 2048
        self.head = nn.Sequential(nn.Linear(feat, 512), nn.ReLU(), nn.Linear(512, int(p["proj_dim"])))
        self.opt = torch.optim.AdamW([*self.trunk.parameters(), *self.head.parameters()], lr=float(p["lr"]),
                                     weight_decay=float(p["weight_decay"]))  # fmt: skip
        self.steps, self.B = int(p["steps"]), int(p["batch"])
        steps = self.steps
        self.sched = torch.optim.lr_scheduler.LambdaLR(
            self.opt,
            lambda s: min(1.0, (s + 1) / max(1, p["warmup"])) * 0.5 * (1 + math.cos(math.pi * s / steps)),
        )
        self.aug = ImageAugment(int(p["shift_px"]), float(p["color_jitter"]))
        self.mean = torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
        self.std = torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)
        self.data = torch.from_numpy(imgs).permute(0, 1, 4, 2, 3)  # (N, V, 3, H, W) uint8
        self.N, self.V = self.data.shape[:2]
        self.g = torch.Generator().manual_seed(int(c["seed"]))
        self.losses: list[float] = []

    def resume(self, ckpt_path: Path, key: dict[str, Any]) -> tuple[int, float]:
        """(start step, training seconds so far): from the checkpoint of an interrupted run, if any."""
        import torch

        if not ckpt_path.exists():
            return 0, 0.0
        ck = torch.load(ckpt_path, map_location="cpu", weights_only=True)  # its own file: plain data
        _check_resumable(ck["key"], key, ckpt_path)
        self.trunk.load_state_dict(ck["trunk"])
        self.head.load_state_dict(ck["head"])
        self.opt.load_state_dict(ck["opt"])
        self.sched.load_state_dict(ck["sched"])
        self.g.set_state(ck["generator"])
        self.losses = list(ck["losses"])
        log.info("resuming pretraining at step %d/%d from %s", int(ck["step"]), self.steps, ckpt_path)
        return int(ck["step"]), float(ck["train_s"])

    def train(self, start: int, ckpt_path: Path, key: dict[str, Any], train_s0: float, t1: float) -> None:
        import torch
        from tqdm import tqdm

        p, g, N, V = self.c["pretrain"], self.g, self.N, self.V
        every = max(1, int(p.get("checkpoint_every", 100)))
        self.trunk.train()
        bar = tqdm(range(start, self.steps), desc="pretrain", disable=not bool(self.c["progress"]), initial=start,
                   total=self.steps)  # fmt: skip
        for step in bar:
            idx = torch.randperm(N, generator=g)[: min(self.B, N)]
            va = torch.randint(V, (len(idx),), generator=g)
            vb = (va + torch.randint(1, V, (len(idx),), generator=g)) % V if V > 1 else va
            xa = self.aug(self.data[idx, va].float() / 255, generator=g)
            xb = self.aug(self.data[idx, vb].float() / 255, generator=g)
            za = self.head(self.trunk((xa - self.mean) / self.std).mean((2, 3)))
            zb = self.head(self.trunk((xb - self.mean) / self.std).mean((2, 3)))
            loss = nt_xent(za, zb, float(p["temperature"]))
            self.opt.zero_grad()
            loss.backward()
            self.opt.step()
            self.sched.step()
            self.losses.append(float(loss.detach()))
            if (step + 1) % every == 0 and step + 1 < self.steps:
                ck = {"key": key, "step": step + 1, "losses": self.losses,
                      "train_s": train_s0 + time.perf_counter() - t1, "trunk": self.trunk.state_dict(),
                      "head": self.head.state_dict(), "opt": self.opt.state_dict(),
                      "sched": self.sched.state_dict(), "generator": g.get_state()}  # fmt: skip
                atomic_torch_save(ck, ckpt_path)

    def write(self, out: Path, cams, render_s: float, train_s: float, start: int) -> dict[str, Any]:
        """The trunk's weights (torchvision names) to `out`, its record `.json` and loss curve `.png`;
        the weights are renamed into place last, so a file at `out` always has its record."""
        import torch

        names, losses, B, N = self.names, self.losses, self.B, self.N
        sd = {
            f"{names[int(k.split('.')[0])]}.{k.split('.', 1)[1]}": v
            for k, v in self.trunk.state_dict().items()
        }
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(out.name + ".partial")
        torch.save(sd, tmp)
        meta = {
            "backbone": self.arch,
            "objective": "cross-view NT-Xent (SimCLR) on pooled layer4 features",
            "renders": {
                "states": int(N),
                "views_per_state": int(self.V),
                "seconds": render_s,
                "cameras": cams,
            },
            "config": self.c,
            "loss_first10": float(np.mean(losses[:10])),
            "loss_last10": float(np.mean(losses[-10:])),
            "chance_loss": float(math.log(2 * min(B, N) - 1)),
            "losses": losses,
            "train_seconds": train_s,
            "samples_per_s": 2 * min(B, N) * self.steps / max(train_s, 1e-9),
            "resumed_at_step": start or None,
        }
        atomic_write_json(out.with_suffix(".json"), meta, indent=1)
        _plot(losses, meta["chance_loss"], out.with_suffix(".png"))
        tmp.replace(out)
        return meta


def _work_files(out: Path) -> tuple[Path, Path]:
    """Where an unfinished run keeps its resume state: the training checkpoint and the renders."""
    return out.with_name(out.name + ".ckpt"), out.with_name(out.name + ".renders.npz")


def _check_resumable(saved: dict, now: dict, path: Path) -> None:
    """Refuse to resume work started with other settings (the result would be neither run)."""
    diff = [k for k in now if saved.get(k) != now[k]]
    if diff:
        raise ValueError(
            f"{path} belongs to an unfinished pretraining run with different {diff}: rerun with the same "
            "settings to resume it, or overwrite=true to start over"
        )


def _plot(losses, chance: float, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3))
    ax.plot(losses, lw=0.8)
    ax.axhline(chance, ls="--", c="grey", label="chance")
    ax.set_xlabel("step")
    ax.set_ylabel("NT-Xent")
    ax.legend()
    ax.set_title("cross-view contrastive pretraining", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
