"""`python -m experiments.robustness.invariance [--episodes 30] [--weights FILE ...]`: do a frozen
trunk's features carry over from the training view to the test views? A diagnostic for the
`pretrain` reading (README, R2): its objective makes the *pooled* layer4 vector view-invariant, the
policy reads the *spatial* layer4 tokens.

Scene states of scripted cube episodes from seeds 8000.. (used by no training, evaluation or
pretraining run) are rendered from the training view (`left`), the two test views (`right` =
symmetric, `top` = novel) and, as a control, a fresh random camera per state drawn from the
pretraining's own camera distribution (`in_range`: conf/pretrain.yaml's ranges, ≥ 15° from the test
views) at the quick preset's 96x128. For each trunk (the random-init ResNet18 every
cell uses, and each `--weights` file) and each feature form, the policy's own tokens (the layer4 map
flattened, 512 x 3 x 4) and their spatial mean (the pooled vector the pretraining objective acts on):

- retrieval: top-1 accuracy of finding a state's training-view features from its test-view features
  among all held-out states (cosine, after per-channel standardisation fitted on the training view
  only); chance is 1/N;
- probe: a ridge regression from training-view features to the cube's position, fitted on the first
  episodes' states and scored (median error, cm) on the held-out episodes' states seen from each view,
  beside the error of predicting the mean.

And, for each weights file, the same retrieval on the states the trunk was pretrained on: the first
`--train-episodes` episodes of its own renders, re-rendered identically from its config (render
seed and settings in `<file>.json`), one camera of a pair against the other, once as trained and
once with the per-state lighting and table colour held at their defaults (same states, same
cameras). High as trained and near chance with the appearance fixed means the objective was solved
through the appearance the two cameras of a state share, not through the scene's geometry.

Test-view renders are only measured, never fitted on. Writes results/invariance.{json,md}; a trunk
that an earlier run there measured on the same states, and that this run was not given (its weights
file gone from this machine), is carried over with the date it was measured.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

OUT = Path(__file__).resolve().parent / "results"
VIEWS = {"same": "left", "symmetric": "right", "novel": "top", "in_range": "pre"}
SEED0 = 8000


def render_states(episodes: int, every: int, hw: tuple[int, int], progress: bool = True) -> dict[str, Any]:
    """Frames (N, H, W, 3) per camera of VIEWS, the cube's position (N, 3) and each state's episode."""
    import mujoco
    from omegaconf import OmegaConf
    from tqdm import tqdm

    from vil.core.config import CONF_DIR
    from vil.sim import AlohaEnv, ViewpointError
    from vil.sim.scripted import ee_joint_trajectory
    from vil.sim.viewpoints import viewpoint_from_config
    from vil.training.trunk_pretraining import random_views

    r = OmegaConf.to_container(OmegaConf.load(CONF_DIR / "pretrain.yaml").render, resolve=True)
    rng = np.random.default_rng(SEED0)
    env = AlohaEnv("transfer_cube", height=hw[0], width=hw[1], viewpoints={"pre": viewpoint_from_config(
        {"name": "pre", "position": [-0.2, 0.0, 0.6], "target": [0.0, 0.6, 0.0]})})  # fmt: skip
    ee = AlohaEnv("transfer_cube", control="ee")
    frames: dict[str, list[np.ndarray]] = {c: [] for c in VIEWS.values()}
    cube, episode = [], []
    try:
        for e in tqdm(range(episodes), desc="invariance renders", disable=not progress):
            actions, pose, _ = ee_joint_trajectory(ee, SEED0 + e, env.task.episode_len)
            env.reset(object_pose=pose)
            for t in range(len(actions)):
                if t % every == 0:
                    while True:  # a camera of the pretraining distribution that sees the table
                        vp = random_views(
                            rng, 1, r["cameras"], r["test_views"], r["min_test_separation_deg"]
                        )[0]
                        try:
                            env.set_viewpoint("pre", viewpoint_from_config(vp))
                            break
                        except ViewpointError:
                            continue
                    mujoco.mj_forward(env.model, env.data)
                    for c, img in env.render(list(frames)).items():
                        frames[c].append(img)
                    cube.append(env.data.qpos[16:19].copy())
                    episode.append(e)
                env.step(actions[t])
    finally:
        env.close()
        ee.close()
    return {"frames": {c: np.stack(v) for c, v in frames.items()}, "cube": np.stack(cube),
            "episode": np.asarray(episode)}  # fmt: skip


def trunk_features(weights: str | None, frames: np.ndarray, batch: int = 64) -> np.ndarray:
    """(N, 512, h, w) raw layer4 features of the frozen ResNet18 trunk the policies use (init seed 0)."""
    import torch

    from vil.models.backbones import build_backbone

    bb = build_backbone("resnet18", weights=weights, freeze=True, init_seed=0).eval()
    out = []
    with torch.no_grad():
        for i in range(0, len(frames), batch):
            x = torch.from_numpy(frames[i : i + batch]).permute(0, 3, 1, 2).float() / 255
            out.append(bb.trunk_forward(x).float().numpy())
    return np.concatenate(out)


def _standardise(train: np.ndarray, *others: np.ndarray) -> list[np.ndarray]:
    """Per-channel standardisation (axis 1) fitted on `train` only, applied to all."""
    axes = (0, *range(2, train.ndim))
    mu, sd = train.mean(axis=axes, keepdims=True), train.std(axis=axes, keepdims=True) + 1e-6
    return [(a - mu) / sd for a in (train, *others)]


def retrieval_top1(gallery: np.ndarray, queries: np.ndarray) -> float:
    """Fraction of queries i whose most cosine-similar gallery row is row i."""
    g = gallery.reshape(len(gallery), -1)
    q = queries.reshape(len(queries), -1)
    g = g / (np.linalg.norm(g, axis=1, keepdims=True) + 1e-12)
    q = q / (np.linalg.norm(q, axis=1, keepdims=True) + 1e-12)
    return float(np.mean(np.argmax(q @ g.T, axis=1) == np.arange(len(q))))


def ridge_probe(x_fit: np.ndarray, y_fit: np.ndarray, alpha: float = 1.0):
    """Ridge regression (dual form: fine with more features than samples) → a predict function."""
    X = x_fit.reshape(len(x_fit), -1).astype(np.float64)
    mx, my = X.mean(0), y_fit.mean(0)
    Xc = X - mx
    K = Xc @ Xc.T
    a = np.linalg.solve(K + alpha * len(X) * np.eye(len(X)), y_fit - my)
    W = Xc.T @ a
    return lambda x: (x.reshape(len(x), -1) - mx) @ W + my


ALPHAS = (0.01, 0.1, 1.0, 10.0, 100.0)


def choose_alpha(x: np.ndarray, y: np.ndarray, groups: np.ndarray) -> float:
    """The ridge strength with the lowest error on held-out groups (episodes) of the fit split, two
    folds: chosen on the training view only."""
    g = np.unique(groups)
    if len(g) < 2:
        return 1.0
    half = np.isin(groups, g[: len(g) // 2])
    err = []
    for alpha in ALPHAS:
        e = 0.0
        for a, b in ((half, ~half), (~half, half)):
            xa, xb = _standardise(x[a], x[b])
            e += float(np.median(np.linalg.norm(ridge_probe(xa, y[a], alpha)(xb) - y[b], axis=1)))
        err.append(e)
    return ALPHAS[int(np.argmin(err))]


def measure(states: dict[str, Any], trunks: dict[str, str | None], fit_fraction: float = 2 / 3) -> dict:
    eps = np.unique(states["episode"])
    fit_eps = eps[: max(1, int(round(fit_fraction * len(eps))))]
    fit = np.isin(states["episode"], fit_eps)
    held = ~fit
    y = states["cube"]
    mean_err = 100 * float(np.median(np.linalg.norm(y[held] - y[fit].mean(0), axis=1)))
    out: dict[str, Any] = {}
    for tname, weights in trunks.items():
        raw = {v: trunk_features(weights, states["frames"][c]) for v, c in VIEWS.items()}
        forms = {"tokens": raw, "pooled": {v: f.mean(axis=(2, 3)) for v, f in raw.items()}}
        for form, feats in forms.items():
            names = list(feats)
            std = dict(zip(names, _standardise(feats["same"], *(feats[v] for v in names[1:])), strict=True))
            # the standardisation of the `same` entry is refitted on the fit split for the probe
            fit_std = _standardise(feats["same"][fit], *(feats[v][held] for v in names))
            alpha = choose_alpha(feats["same"][fit], y[fit], states["episode"][fit])
            probe = ridge_probe(fit_std[0], y[fit], alpha)
            row: dict[str, Any] = {"ridge_alpha": alpha}
            for v, z in zip(names, fit_std[1:], strict=True):  # test views: measured, never fitted
                err = 100 * float(np.median(np.linalg.norm(probe(z) - y[held], axis=1)))
                row[v] = {
                    "retrieval_top1": retrieval_top1(std["same"][held], std[v][held]),
                    "probe_cm": err,
                }
            out[f"{tname}/{form}"] = row
    return {"states": int(len(y)), "held_out_states": int(held.sum()), "chance_top1": 1 / int(held.sum()),
            "mean_predictor_cm": mean_err, "results": out}  # fmt: skip


def own_states(weights: str, episodes: int) -> dict[str, Any]:
    """Cross-view retrieval on the first `episodes` episodes of the states `weights` was pretrained on
    (re-rendered from the run's recorded config), for that trunk and the random-init one."""
    from vil.training.trunk_pretraining import render_pairs

    meta = json.loads(Path(weights).with_suffix(".json").read_text())
    r = {**meta["config"]["render"], "episodes": episodes, "seed": meta["config"]["seed"]}
    imgs, _ = render_pairs(r, progress=False)  # (N, 2, H, W, 3): the run's first N states, both cameras
    # the same states and cameras with the per-state lighting and table colour held at their defaults
    # (the generator draws the same numbers, so only the appearance changes): can the trunk match
    # the geometry, or only the appearance both cameras of a state share?
    fixed = {**r, "light_scale": [1.0, 1.0], "light_jitter": 0.0, "table_scale": [1.0, 1.0]}
    imgs_fixed, _ = render_pairs(fixed, progress=False)
    out: dict[str, Any] = {"states": int(len(imgs))}
    for tname, w in (("random-init", None), (Path(weights).stem, weights)):
        for tag, ims in (("", imgs), (" (default lighting + table)", imgs_fixed)):
            a, b = trunk_features(w, ims[:, 0]), trunk_features(w, ims[:, 1])
            for form, fa, fb in (("tokens", a, b), ("pooled", a.mean(axis=(2, 3)), b.mean(axis=(2, 3)))):
                out[f"{tname}/{form}{tag}"] = retrieval_top1(*_standardise(fa, fb))
    return out


def to_markdown(res: dict) -> str:
    lines = [
        "# Do frozen trunk features carry over from the training view? (`python -m experiments.robustness.invariance`)",
        "",
        f"{res['date']}; {res['states']} cube states ({res['episodes']} scripted episodes, seeds {SEED0}..), "
        f"{res['held_out_states']} held out; 96x128; every trunk frozen, init seed 0 where random.",
        f"Retrieval chance {100 * res['chance_top1']:.1f} %; predicting the mean cube position errs "
        f"{res['mean_predictor_cm']:.1f} cm.",
        *(
            [
                "Carried over from earlier runs on the same states (weights no longer on the machine): "
                + ", ".join(f"`{k}` ({d})" for k, d in res["carried_over"].items())
                + "."
            ]
            if res.get("carried_over")
            else []
        ),  # fmt: skip
        "",
        "| trunk / features | retrieval top-1 same→symmetric | same→novel | same→in_range | probe cm: same | symmetric | novel | in_range |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for key, r in res["results"].items():
        lines.append(
            "| "
            + key
            + " | "
            + " | ".join(f"{100 * r[v]['retrieval_top1']:.0f} %" for v in ("symmetric", "novel", "in_range"))
            + " | "
            + " | ".join(f"{r[v]['probe_cm']:.1f}" for v in ("same", "symmetric", "novel", "in_range"))
            + " |"
        )
    lines += [
        "",
        "`tokens`: the layer4 map the policy reads (flattened); `pooled`: its spatial mean, what the",
        "pretraining objective acts on. `in_range`: a new random camera per state from the pretraining's",
        "distribution (the views the objective was trained to match, on unseen states). The same→same",
        "retrieval is 100 % by construction and not listed.",
    ]
    for w, own in res.get("own_states", {}).items():
        lines += [
            "",
            f"On {own['states']} of the states `{w}` was pretrained on (re-rendered; camera A → camera B "
            f"of each state; chance {100 / own['states']:.1f} %):",
            "",
            "| trunk / features | retrieval top-1 |",
            "|---|---|",
            *(f"| {k} | {100 * v:.0f} % |" for k, v in own.items() if k != "states"),
        ]
    return "\n".join(lines) + "\n"


def _describe(weights: str | None) -> str:
    """How a trunk was initialised, without this machine's paths: a file by name and content hash."""
    if weights is None:
        return "random-init (torchvision, weights=None), init seed 0"
    import hashlib

    return f"{Path(weights).name} (sha256 {hashlib.sha256(Path(weights).read_bytes()).hexdigest()[:12]})"


def carry_over(res: dict[str, Any], prev: dict[str, Any] | None) -> dict[str, Any]:
    """`res` with the trunks an earlier run `prev` measured and this one did not (a weights file that
    is no longer on this machine) carried over: their result rows, own-state retrievals and
    descriptions, each listed under `carried_over` with the date it was measured. Only from a run on
    the same states (episodes, every, state and held-out counts); the random-init trunk is always
    measured afresh."""
    same = prev is not None and all(
        prev.get(k) == res[k] for k in ("episodes", "every", "states", "held_out_states")
    )
    if not same:
        return res
    out = {**res, "results": dict(res["results"]), "own_states": dict(res.get("own_states", {})),
           "weights": dict(res["weights"]), "carried_over": dict(prev.get("carried_over", {}))}  # fmt: skip
    for trunk, desc in prev.get("weights", {}).items():
        if trunk in res["weights"]:
            out["carried_over"].pop(trunk, None)  # measured again now
            continue
        out["weights"][trunk] = desc
        out["results"].update({k: v for k, v in prev["results"].items() if k.split("/", 1)[0] == trunk})
        if trunk in prev.get("own_states", {}):
            out["own_states"][trunk] = prev["own_states"][trunk]
        out["carried_over"].setdefault(trunk, prev["date"])
    return out


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m experiments.robustness.invariance",
                                 description=__doc__.splitlines()[0])  # fmt: skip
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--every", type=int, default=50, help="a state every this many control steps")
    ap.add_argument("--weights", nargs="*", default=None,
                    help="trunk weight files compared with the random-init trunk (missing ones are skipped; "
                         "default: the file of each mechanism with a pretrained trunk, vil.core.config.trunk_mechanisms)")  # fmt: skip
    ap.add_argument("--train-episodes", type=int, default=4, help="episodes of each run's own renders")
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--progress", action=argparse.BooleanOptionalAction, default=True)
    a = ap.parse_args(argv)
    import torch

    from vil.core.config import ensure_render_backend

    ensure_render_backend()
    torch.set_num_threads(2)
    from vil.training.trunk_pretraining import trunk_file, trunk_mechanisms

    made_by = {str(trunk_file(m)): f"python -m vil.pretrain mechanism={m}" for m in trunk_mechanisms()}
    trunks: dict[str, str | None] = {"random-init": None}
    for w in list(made_by) if a.weights is None else a.weights:
        if Path(w).is_file():
            trunks[Path(w).stem] = w
        else:
            print(
                f"skipping {w}: no such file (`{made_by.get(w, 'python -m vil.pretrain out=<it>')}` makes it)"
            )
    t = time.perf_counter()
    states = render_states(a.episodes, a.every, (96, 128), a.progress)
    res = {"date": time.strftime("%Y-%m-%d %H:%M:%S"), "episodes": a.episodes, "every": a.every,
           "weights": {k: _describe(v) for k, v in trunks.items()},
           **measure(states, trunks)}  # fmt: skip
    res["own_states"] = {Path(w).stem: own_states(w, a.train_episodes) for w in trunks.values() if w}
    res["seconds"] = time.perf_counter() - t
    prev_file = a.out / "invariance.json"
    res = carry_over(res, json.loads(prev_file.read_text()) if prev_file.is_file() else None)
    a.out.mkdir(parents=True, exist_ok=True)
    for name, text in (("invariance.json", json.dumps(res, indent=1)), ("invariance.md", to_markdown(res))):
        tmp = a.out / f"{name}.partial"
        tmp.write_text(text)
        os.replace(tmp, a.out / name)
    print(to_markdown(res))


if __name__ == "__main__":
    main()
