"""A table's rows as Markdown (with the insertion stages, extra horizons, paired comparisons and
per-cell compute), CSV and LaTeX."""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping, Sequence
from typing import Any

from vil.table.layout import TASKS, VIEWS
from vil.table.reduce import cell_cost
from vil.table.sources import method_of


def comparisons_markdown(comps: Sequence[dict[str, Any]]) -> str:
    if not comps:
        return ""
    lines = ["## Paired comparisons (exact McNemar on the shared evaluation seeds, α = 0.05)", "",
             "| task | a vs b | view | training seeds | pairs | a − b (points) | a only / b only | p | "
             "detectable at 80 % power |", "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for c in comps:
        if c["status"] != "ok":
            if c["status"] == "unpaired":
                lines.append(f"| {c['task']} | {c['a']} vs {c['b']} | {c['view']} | | | | | unpaired: "
                             "some cell kept no per-trial outcomes | |")  # fmt: skip
            continue
        det = "none at this n" if c["detectable_80"] is None else f"{100 * c['detectable_80']:.1f} points"
        star = " *" if c["p"] < 0.05 else ""
        left = c.get("unpaired_seeds") or {}
        seeds = str(c["seeds"]) + "".join(f" (not {s}: {why})" for s, why in left.items())
        lines.append(
            f"| {c['task']} | {c['a']} vs {c['b']} | {c['view']} | {seeds} | {c['n']} | "
            f"{100 * c['diff']:+.1f} | {c['a_only']} / {c['b_only']} | {c['p']:.3g}{star} | {det} |"
        )
    lines.append("")
    lines.append("`*`: p < 0.05. 'detectable': the smallest difference McNemar finds with 80 % power at this "
                 "number of pairs and this share of discordant pairs (Connor 1987).")  # fmt: skip
    return "\n".join(lines) + "\n\n"


def _cell_text(r: dict[str, Any], interval: bool = True) -> str:
    if r["status"] != "ok":
        return r["status"]
    s = f"{r['mean']:.1f}"
    s += f" ± {r['std']:.1f}" if r["std"] is not None else ""
    if interval:
        s += f" [{r['wilson95'][0]:.0f}, {r['wilson95'][1]:.0f}]"
    return s


def _paper_text(r: dict[str, Any]) -> str:
    return "n/a" if r["paper"] is None else f"{r['paper']:.1f}"


def compute_markdown(cells: Sequence[dict[str, Any]], methods: Sequence[str]) -> str:
    """The per-cell compute section: what each done cell recorded of itself, in minutes, by task and
    method (the table's order) and seed, and the sum; cells restored without timings are named."""
    done = [c for c in cells if c["status"] == "done"]
    timed = [c for c in done if not c.get("untimed")]
    if not timed:
        return ""
    order = {m: i for i, m in enumerate(methods)}
    timed.sort(key=lambda c: (TASKS.index(c["task"]) if c["task"] in TASKS else 9,
                              order.get(method_of(c), len(order)), c["seed"]))  # fmt: skip
    out = io.StringIO()
    out.write(
        "## Compute per cell (minutes, from each cell's own record)\n\n"
        "| task | method | seed | training | set-up & feature caches | evaluation | total | samples/s |\n"
        "|---|---|---|---|---|---|---|---|\n"
    )
    total = {"train_s": 0.0, "setup_s": 0.0, "eval_s": 0.0, "total_s": 0.0}
    partial = False
    for c in timed:
        r = cell_cost(c)
        for k in total:
            total[k] += r[k]
        partial = partial or r["train_last_attempt_only"]
        sps = f"{r['samples_per_s']:.1f}" if r["samples_per_s"] else "?"
        mins = [f"{r[k] / 60:.1f}" for k in ("train_s", "setup_s", "eval_s", "total_s")]
        if r["train_last_attempt_only"]:
            mins[0] += " †"
        out.write(f"| {c['task']} | `{method_of(c)}` | {c['seed']} | {' | '.join(mins)} | {sps} |\n")
    out.write(
        f"| all | {len(timed)} cells | | "
        + " | ".join(f"{total[k] / 3600:.2f} h" for k in ("train_s", "setup_s", "eval_s", "total_s"))
        + " | |\n\n"
    )
    if partial:
        out.write(
            "†: trained in more than one attempt (its log folder holds several) before the training "
            "clock spanned attempts: the figure is the last attempt's time only, short of what the cell "
            "took.\n\n"
        )
    untimed = [c for c in done if c.get("untimed")]
    if untimed:
        out.write(
            "Not recorded (restored from an older table file that kept no timings): "
            + ", ".join(f"`{method_of(c)}` {c['task']} seed {c['seed']}" for c in untimed)
            + ".\n\n"
        )
    return out.getvalue()


def horizons_markdown(by_steps: Mapping[str, Sequence[dict[str, Any]]]) -> str:
    out = io.StringIO()
    for h, rows in by_steps.items():
        for task in dict.fromkeys(r["task"] for r in rows):
            out.write(f"## {task} evaluated for {h} steps (the same policies and evaluation seeds)\n\n")
            # cells trained before the longer evaluation existed have none: each row names its seeds
            out.write(
                "| method | "
                + " | ".join(VIEWS)
                + " | training seeds |\n|---|"
                + "---|" * (len(VIEWS) + 1)
                + "\n"
            )
            for m in dict.fromkeys(r["method"] for r in rows if r["task"] == task):
                rs = {r["view"]: r for r in rows if r["task"] == task and r["method"] == m}
                label = next(iter(rs.values()))["label"]
                seeds = sorted({s for r in rs.values() for s in r.get("seeds") or []})
                out.write(
                    f"| {label} (`{m}`) | "
                    + " | ".join(_cell_text(rs[v]) for v in VIEWS if v in rs)
                    + f" | {', '.join(map(str, seeds))} |\n"
                )
            out.write("\n")
    return out.getvalue()


def to_markdown(
    rows, cap: str, title: str = "Table I (reproduction)", comps=None, horizons=None, compute: str = ""
) -> str:
    out = io.StringIO()
    out.write(f"# {title}\n\n")
    if cap.startswith("SMOKE PRESET"):  # said before the numbers, not only in the caption below them
        out.write(f"> **{cap.split('. ')[0]}.**\n\n")
    for task in dict.fromkeys(r["task"] for r in rows):
        out.write(
            f"## {task}\n\n| method | " + " | ".join(f"{v} (ours) | {v} (paper)" for v in VIEWS) + " |\n"
        )
        out.write("|---|" + "---|---|" * len(VIEWS) + "\n")
        for m in dict.fromkeys(r["method"] for r in rows if r["task"] == task):
            rs = {r["view"]: r for r in rows if r["task"] == task and r["method"] == m}
            label = next(iter(rs.values()))["label"]
            cells = " | ".join(f"{_cell_text(rs[v])} | {_paper_text(rs[v])}" for v in VIEWS if v in rs)
            out.write(f"| {label} (`{m}`) | {cells} |\n")
        out.write("\n")
    stage = [r for r in rows if r["status"] == "ok" and r["task"] == "insertion"]
    if stage:
        out.write("## Insertion reward stages (% of trials reaching each stage, pooled over seeds)\n\n")
        out.write(
            "| method | view | 1 touch both | 2 both lifted | 3 peg in socket | 4 peg touches pin (success) |\n|---|---|---|---|---|---|\n"
        )
        for r in stage:
            st = r["stage_rates"]
            out.write(
                f"| {r['label']} | {r['view']} | " + " | ".join(f"{st[s]:.0f}" for s in sorted(st)) + " |\n"
            )
        out.write("\n")
    out.write(horizons_markdown(horizons or {}))
    out.write(comparisons_markdown(comps or []))
    out.write(compute)
    out.write(f"*{cap}*\n")
    return out.getvalue()


def to_csv(rows) -> str:
    out = io.StringIO()
    w = csv.writer(out)
    w.writerow(
        [
            "task",
            "method",
            "view",
            "status",
            "mean",
            "std",
            "wilson_lo",
            "wilson_hi",
            "successes",
            "trials",
            "seeds",
            "paper",
        ]
    )
    for r in rows:
        ok = r["status"] == "ok"
        w.writerow([
            r["task"], r["method"], r["view"], r["status"],
            f"{r['mean']:.2f}" if ok else "", f"{r['std']:.2f}" if ok and r["std"] is not None else "",
            f"{r['wilson95'][0]:.2f}" if ok else "", f"{r['wilson95'][1]:.2f}" if ok else "",
            r.get("successes", ""), r.get("trials", ""), " ".join(map(str, r["seeds"])),
            "" if r["paper"] is None else r["paper"],
        ])  # fmt: skip
    return out.getvalue()


def to_latex(rows, cap: str) -> str:
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    labels = {r["method"]: r["label"] for r in rows}  # the methods in the rows' order
    lines = [
        "\\begin{table}[t]\\centering\\small",
        "\\begin{tabular}{ll" + "c" * len(labels) + "}",
        "\\toprule",
        "task & view & " + " & ".join(label.replace("&", "\\&") for label in labels.values()) + " \\\\",
        "\\midrule",
    ]
    for task in tasks:
        for v in VIEWS:
            cells = []
            for m in labels:
                r = next((r for r in rows if r["task"] == task and r["method"] == m and r["view"] == v), None)
                if r is None:
                    cells.append("")
                    continue
                ours = _cell_text(r, interval=False).replace("±", "$\\pm$")
                cells.append(f"{ours} ({_paper_text(r)})")
            lines.append(f"{task.replace('_', ' ')} & {v} & " + " & ".join(cells) + " \\\\")
        lines.append("\\midrule")
    lines[-1] = "\\bottomrule"
    tex_cap = cap.replace("%", "\\%").replace("&", "\\&")
    lines += ["\\end{tabular}", "\\caption{Ours (paper). " + tex_cap + "}", "\\end{table}"]
    return "\n".join(lines) + "\n"
