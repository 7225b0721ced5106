"""The simulated appearance gap: table + bar chart from the runs' evaluation folders.

    python -m experiments.alignment.gap          # after the runs in README.md ("Runs")

Reads `<run>/eval[/<look>-look]/<view>/metrics.json` of each run below and writes gap.md, gap.json
and gap.png into `--out` (default: results/ here). Missing evaluations print as missing.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

HERE = Path(__file__).parent
RUNS = {  # label -> (run folder under outputs/train, training look, alignment)
    "A act (robot-look data)": ("act", "robot", "none"),
    "B act_hhlook (handheld-look data)": ("act_hhlook", "handheld", "none"),
    "C act_hhlook_inpaint (handheld-look data, aligned)": ("act_hhlook_inpaint", "handheld", "inpaint_sim"),
    "D act_inpaint (robot-look data, aligned)": ("act_inpaint", "robot", "inpaint_sim"),
}
VIEWS = ("same", "symmetric", "novel")


def _metrics(root: Path, run: str, look: str, view: str) -> dict | None:
    base = root / run / "transfer_cube" / "seed0" / "eval"
    f = (base if look == "robot" else base / f"{look}-look") / view / "metrics.json"
    return json.loads(f.read_text()) if f.exists() else None


def _cell(m: dict | None) -> str:
    if m is None:
        return "missing"
    lo, hi = m.get("wilson95", [None, None])
    ci = f" [{100 * lo:.0f}, {100 * hi:.0f}]" if lo is not None else ""
    return f"{m['successes']}/{m['n']}{ci}"


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--train-root", type=Path, default=Path("outputs/train"))
    ap.add_argument("--out", type=Path, default=HERE / "results")
    a = ap.parse_args(argv)
    rows, data = [], {}
    for label, (run, train_look, align) in RUNS.items():
        robot = {v: _metrics(a.train_root, run, "robot", v) for v in VIEWS}
        own = _metrics(a.train_root, run, "handheld", "same") if train_look == "handheld" else robot["same"]
        data[label] = {"run": run, "train_look": train_look, "alignment": align,
                       "robot_look": {v: m and {k: m[k] for k in ("successes", "n", "success_rate", "stage_rates")}
                                      for v, m in robot.items()},
                       "alignment_stats": {v: (m or {}).get("alignment") for v, m in robot.items()}}  # fmt: skip
        rows.append(
            f"| {label} | {align} | {_cell(own)} | " + " | ".join(_cell(robot[v]) for v in VIEWS) + " |"
        )
    md = [
        "Transfer cube, quick preset (50 demos, 96x128, ACT with frozen random-init ResNet18, 2000 steps), "
        "training seed 0, evaluation seeds 1000-1019; successes / 20 [Wilson 95 % interval, %].",
        "",
        "| run | alignment | training look, same view | robot look: same | symmetric | novel |",
        "|---|---|---|---|---|---|",
        *rows,
    ]
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "gap.md").write_text("\n".join(md) + "\n")
    (a.out / "gap.json").write_text(json.dumps(data, indent=1))
    _plot(data, a.out / "gap.png")
    print("\n".join(md))
    return data


def _plot(data: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(8, 3.4))
    labels = list(data)
    w = 0.8 / len(labels)
    for i, lab in enumerate(labels):
        vals = [
            (data[lab]["robot_look"][v] or {}).get("success_rate", np.nan) * 100
            if data[lab]["robot_look"][v]
            else np.nan
            for v in VIEWS
        ]
        ax.bar(np.arange(len(VIEWS)) + i * w, vals, w, label=lab.split(" (")[0])
    ax.set_xticks(np.arange(len(VIEWS)) + 0.4 - w / 2, VIEWS)
    ax.set_ylabel("success on the robot look (%)")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=7)
    ax.set_title("Simulated appearance gap: handheld-look training, robot-look evaluation", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
