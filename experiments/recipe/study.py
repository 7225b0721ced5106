"""The recipe study's cells and report (experiments/recipe/README.md).

    python -m experiments.recipe.study list                  # the cells, with their commands
    python -m experiments.recipe.study run e4 e1 ...         # train (resumes) and evaluate, in order
    python -m experiments.recipe.study report                # results/ from what was measured

A vil cell is `python -m vil.train <overrides> run_dir=outputs/recipe/<cell>/seed<k>` and then
`python -m vil.eval` of that folder on the three views at 50 trials (evaluation seeds 1000-1049); a
LeRobot cell is `experiments.lerobot.act` with its variant and seed. Both resume: a finished training
or evaluated condition is skipped. The blind probe (E0) is `vil.eval blind=[exocentric]` on the same
and symmetric views of the cells named in BLIND.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
VIEWS = ("same", "symmetric", "novel")
BLIND_VIEWS = ("same", "symmetric")
N_TRIALS, EVAL_SEED = 50, 1000
OUT = ROOT / "outputs" / "recipe"

# E1/E2 at LeRobot's budget also take LeRobot's data split and CVAE depth (README, Cells)
LEROBOT_DATA = ["loader.train_split=1.0", "policy.n_vae_layers=4"]
EXO_FT = ["encoder.exocentric.freeze=false", "encoder.exocentric.finetune=true", "encoder.exocentric.lr=1e-5"]


@dataclass(frozen=True)
class Cell:
    """One cell: `overrides` of vil.train (vil), or a LeRobot variant (`lerobot`: trained | frozen)."""

    id: str
    label: str
    overrides: tuple[str, ...] = ()
    seed: int = 0
    lerobot: str | None = None
    blind: bool = False  # also run the exocentric-blind probe (E0)

    @property
    def run_dir(self) -> Path:
        return OUT / self.id.rsplit("_s", 1)[0] / f"seed{self.seed}" if self.lerobot is None else self.served

    @property
    def served(self) -> Path:
        return ROOT / "outputs" / "served" / self.served_name

    @property
    def served_name(self) -> str:
        from experiments.lerobot.act import run_name

        return run_name("transfer_cube", self.seed, self.lerobot or "trained")


def _cells() -> dict[str, Cell]:
    c: list[Cell] = []
    for s in (0, 1, 2):
        sfx = f"_s{s}"
        c += [
            Cell(f"e4{sfx}", "E4 act, frozen, quick budget (fixed)", ("experiment=act",), s, blind=s == 0),
            Cell(
                f"e4_pooled{sfx}",
                "E4 act, frozen, quick budget, pooled statistics",
                ("experiment=act", "encoder.feature_stats=pooled"),
                s,
            ),  # fmt: skip
            Cell(
                f"e4_none{sfx}",
                "E4 act, frozen, quick budget, raw trunk features (added after the dead-channel diagnostic)",
                ("experiment=act", "encoder.feature_stats=none"),
                s,
            ),
            Cell(
                f"e1{sfx}",
                "E1 act, frozen, LeRobot budget",
                ("experiment=act", "train_recipe=lerobot_budget", *LEROBOT_DATA),
                s,
                blind=s == 0,
            ),  # fmt: skip
            Cell(
                f"e2_lerobot{sfx}",
                "E2 act, trunk trained, LeRobot budget",
                ("experiment=act", "train_recipe=trained", *LEROBOT_DATA),
                s,
            ),  # fmt: skip
            Cell(
                f"e2_quick{sfx}",
                "E2 act, trunk trained, quick budget",
                ("experiment=act", "freeze_backbones=false", "trunk_lr=1e-5"),
                s,
            ),  # fmt: skip
            Cell(f"lerobot{sfx}", "LeRobot ACT (trunk trained)", seed=s, lerobot="trained", blind=s == 0),
            Cell(f"e3{sfx}", "E3 LeRobot ACT, trunk frozen", seed=s, lerobot="frozen"),
            Cell(f"p{sfx}", "P act, recipe=lerobot_act", ("experiment=act", "train_recipe=lerobot_act"), s),
        ]
        for init, w in (("random", "null"), ("imagenet", "imagenet")):
            base = (
                "experiment=vil_effnet_imagenet",
                f"encoder.exocentric.weights={w}",
                "train_recipe=lerobot_budget",
            )
            c += [
                Cell(f"e6_{init}_frozen{sfx}", f"E6 EffNet-Lite0 {init}, frozen", base, s),
                Cell(f"e6_{init}_trained{sfx}", f"E6 EffNet-Lite0 {init}, trained", (*base, *EXO_FT), s),
            ]
    return {x.id: x for x in c}


CELLS = _cells()


def _env() -> dict[str, str]:
    return {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "VIL_THREADS": "1"}


def _vil(*args: str) -> None:
    cmd = [sys.executable, "-m", *args]
    print("+", " ".join(cmd), flush=True)
    subprocess.run(cmd, cwd=ROOT, env=_env(), check=True)


def run(cell: Cell) -> None:
    """Train (resumes; a finished run is skipped by vil.train) and evaluate one cell."""
    views = f"viewpoints=[{','.join(VIEWS)}]"
    if cell.lerobot is not None:
        _vil("experiments.lerobot.act", "--seed", str(cell.seed), "--variant", cell.lerobot)
        ckpt = (
            ROOT
            / "outputs"
            / "lerobot_train"
            / cell.served_name
            / "checkpoints"
            / "last"
            / "pretrained_model"
        )
        where = [f"policy_server.checkpoint={ckpt}", f"policy_server.name={cell.served_name}"]
    else:
        _vil(
            "vil.train",
            *cell.overrides,
            f"seed={cell.seed}",
            f"run_dir={cell.run_dir}",
            "trainer.progress=false",
        )
        where = [f"run_dir={cell.run_dir}"]
        _vil(
            "vil.eval",
            *where,
            views,
            f"n_trials={N_TRIALS}",
            f"seed={EVAL_SEED}",
            "videos=1",
            "progress=false",
        )
    if cell.blind:
        _vil("vil.eval", *where, f"viewpoints=[{','.join(BLIND_VIEWS)}]", "blind=[exocentric]",
             f"n_trials={N_TRIALS}", f"seed={EVAL_SEED}", "videos=1", "progress=false")  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    sub.add_parser("list")
    r = sub.add_parser("run")
    r.add_argument("cells", nargs="+", help=f"cell ids, e.g. e4_s0 (valid: {', '.join(CELLS)})")
    sub.add_parser("report")
    args = ap.parse_args(argv)
    if args.cmd == "list":
        for c in CELLS.values():
            print(f"{c.id:24s} {c.label}  {' '.join(c.overrides) or c.lerobot}")
    elif args.cmd == "run":
        bad = [c for c in args.cells if c not in CELLS]
        if bad:
            raise SystemExit(f"error: unknown cell(s) {bad}; valid: {', '.join(CELLS)}")
        for c in args.cells:
            run(CELLS[c])
    else:
        from experiments.recipe.report import write_report

        write_report(OUT, HERE / "results")


if __name__ == "__main__":
    main()
