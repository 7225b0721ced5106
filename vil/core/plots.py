"""PNG figures people look at: the viewpoint-grid curve and Table I's grouped bars (matplotlib, Agg)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from vil.core.io import atomic_path

__all__ = ["plot_grid", "plot_table", "save_figure"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: Path) -> None:
    """`fig` to `path` atomically (a reader never sees half a PNG), then closed."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, bbox_inches="tight")
    _plt().close(fig)


_save = save_figure


def plot_grid(series: Mapping[str, tuple[dict[str, Any], Mapping[str, dict[str, Any]]]], path: Path) -> None:
    """series: label -> (grid summary, {condition: metrics}). Azimuth curve with Wilson 95 % bands;
    elevation and distance points beside it."""
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), gridspec_kw={"width_ratios": [3, 1, 1]})
    for label, (summary, results) in series.items():
        for ax, axis in zip(axes, ("azimuth", "elevation", "distance"), strict=True):
            pts = sorted(
                (r["grid"]["offset"], r["success_rate"], r["wilson95"])
                for r in results.values()
                if r["grid"]["axis"] == axis
            )
            if axis != "azimuth":  # the training view (azimuth 0) anchors the other axes too
                pts += [
                    (0.0, r["success_rate"], r["wilson95"])
                    for r in results.values()
                    if r["grid"]["axis"] == "azimuth" and r["grid"]["offset"] == 0
                ]
                pts.sort()
            if not pts:
                continue
            xs = [p[0] * (100 if axis == "distance" else 1) for p in pts]
            ys = [100 * p[1] for p in pts]
            lo = [100 * p[2][0] for p in pts]
            hi = [100 * p[2][1] for p in pts]
            name = label if axis != "azimuth" else f"{label} (AUC {summary.get('auc', float('nan')):.2f})"
            (line,) = ax.plot(xs, ys, "o-", label=name)
            ax.fill_between(xs, lo, hi, color=line.get_color(), alpha=0.15)
    for ax, (axis, unit) in zip(
        axes, (("azimuth", "deg"), ("elevation", "deg"), ("distance", "%")), strict=True
    ):
        ax.axhline(50, color="grey", lw=0.8, ls="--")
        ax.set_xlabel(
            f"{axis} offset from the training view ({unit})"
            if axis == "azimuth"
            else f"{axis} offset ({unit})"
        )
        ax.set_ylim(-3, 103)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("success (%)")
    axes[0].legend(fontsize=8)
    fig.suptitle("Success vs viewpoint offset (Wilson 95 % bands)")
    _save(fig, path)
    plt.close(fig)


def plot_table(
    rows: Sequence[dict[str, Any]],
    methods: Sequence[str],
    views: Sequence[str],
    tasks: Sequence[str],
    path: Path,
    caption: str = "",
) -> None:
    """Grouped bars per task: x = view, one bar per method (ours, mean over seeds, with the seed
    std as error bar) and the paper's value as a black tick on each bar. A 0 % bar is drawn as a
    hatched stub labelled 0, and a cell without a value says why (n/a, missing, failed)."""
    plt = _plt()
    import numpy as np

    fig, axes = plt.subplots(1, len(tasks), figsize=(6.5 * len(tasks), 4.2), squeeze=False)
    width = 0.8 / max(1, len(methods))
    cmap = plt.get_cmap("tab10")
    for ax, task in zip(axes[0], tasks, strict=True):
        for j, m in enumerate(methods):
            for i, v in enumerate(views):
                r = next((r for r in rows if r["task"] == task and r["method"] == m and r["view"] == v), None)
                x = i + (j - (len(methods) - 1) / 2) * width
                if r is None:
                    continue
                if r.get("mean") is not None:
                    ax.bar(
                        x,
                        r["mean"],
                        width,
                        color=cmap(j),
                        yerr=r.get("std") or 0,
                        capsize=2,
                    )
                    if r["mean"] < 1.5:  # a 0 % bar has no height: a coloured stub and a label show it
                        ax.bar(x, 1.5, width, color=cmap(j), hatch="//", edgecolor="white", lw=0)
                        ax.text(x, 2.0, f"{r['mean']:.0f}", ha="center", va="bottom", fontsize=6)
                elif r.get("status") not in (None, "ok"):  # n/a, missing, failed: said, not left blank
                    ax.text(x, 2.0, str(r["status"]), ha="center", va="bottom", fontsize=5, rotation=90)
                if r.get("paper") is not None:
                    ax.plot([x - width / 2, x + width / 2], [r["paper"]] * 2, color="black", lw=1.5)
        ax.set_xticks(np.arange(len(views)), views)
        ax.set_title(task)
        ax.set_ylim(0, 105)
        ax.set_ylabel("success (%)")
        ax.grid(axis="y", alpha=0.3)
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles = [Patch(color=cmap(j), label=m) for j, m in enumerate(methods)]
    handles.append(Line2D([], [], color="black", lw=1.5, label="paper (Table I)"))
    fig.legend(handles=handles, loc="upper center", ncol=len(handles), fontsize=8, bbox_to_anchor=(0.5, 1.04))
    if caption:
        fig.text(0.5, -0.02, caption, ha="center", va="top", fontsize=7, wrap=True)
    if caption.startswith("SMOKE PRESET"):
        for ax in axes[0]:
            ax.text(0.5, 0.5, "smoke: plumbing only", transform=ax.transAxes, ha="center", va="center",
                    fontsize=16, color="red", alpha=0.35, rotation=20)  # fmt: skip
    _save(fig, path)
    plt.close(fig)
