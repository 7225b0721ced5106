"""A table's rows and cells pooled over training seeds, for the studies' reports.
`pooled` gives successes / trials per method and view of a table's rows (vil.table's robustness layout),
which `shifted_mean` and `best_mechanisms` read; `grid_curves` pools the viewpoint grid's points over
the training seeds, with their summary; `cell_costs` / `costs_markdown` say what each method's cells
cost on the machine that trained them; `ablation_counts` / `ablation_counts_markdown` set the cells also
evaluated with `ablate=[...]` beside their plain figures; `update_archive` keeps a report's merged cells
and these rows when the sweep folders go."""

from __future__ import annotations

import statistics
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from vil.core.io import atomic_write_text, read_json
from vil.table import load_cells, method_of

SHIFTED = ("symmetric", "novel")  # the test views away from the training view


def pooled(rows: Sequence[Mapping[str, Any]], task: str = "transfer_cube") -> dict[str, dict[str, Any]]:
    """method -> view -> {successes, trials, rate} of the rows that were measured."""
    out: dict[str, dict[str, Any]] = {}
    for r in rows:
        if r["task"] == task and r["status"] == "ok":
            out.setdefault(r["method"], {})[r["view"]] = {
                "successes": r["successes"],
                "trials": r["trials"],
                "rate": r["successes"] / r["trials"],
            }
    return out


def shifted_mean(p: Mapping[str, Any], m: str) -> float | None:
    """Mean success rate of method `m` over the shifted views of pooled results `p`; None unless both are in."""
    v = p.get(m, {})
    return sum(v[s]["rate"] for s in SHIFTED) / 2 if all(s in v for s in SHIFTED) else None


def best_mechanisms(p: Mapping[str, Any], k: int = 2) -> list[str]:
    """The `k` methods with a mechanism tag (`act+plucker`) of highest `shifted_mean` in pooled results `p`."""
    cands = [m for m in p if "+" in m and shifted_mean(p, m) is not None]
    return sorted(cands, key=lambda m: -shifted_mean(p, m))[:k]


def grid_curves(cells: Sequence[Mapping[str, Any]], task: str = "transfer_cube") -> dict[str, Any]:
    """method -> (grid summary, pooled grid points) over the done cells evaluated on the grid."""
    from vil.evaluate.conditions import grid_summary
    from vil.evaluate.metrics import wilson

    out: dict[str, Any] = {}
    for m in dict.fromkeys(method_of(c) for c in cells):
        pts: dict[str, dict[str, Any]] = {}
        for c in cells:
            if method_of(c) != m or c["task"] != task or c["status"] != "done":
                continue
            for label, e in c["eval"].items():
                if not label.startswith("grid/") or not e.get("grid") or e.get("n") is None:
                    continue
                q = pts.setdefault(label, {"grid": e["grid"], "successes": 0, "n": 0})
                q["successes"] += e["successes"]
                q["n"] += e["n"]
        for q in pts.values():
            q["success_rate"] = q["successes"] / q["n"]
            q["wilson95"] = list(wilson(q["successes"], q["n"]))
        if pts:
            out[m] = (grid_summary(pts), pts)
    return out


def cell_costs(cells: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """`task/method` -> training cost measured in its finished cells: n, and median / min / max of
    samples/s, set-up s (frozen-feature caching), fit s and wall s; `samples_per_s_over_act` is the
    ratio of medians to `act`'s cells of the same task (absent without them). Cells from a table JSON
    (no training record) are skipped."""
    groups: dict[str, list[Mapping[str, Any]]] = {}
    for c in cells:
        t = c.get("train") or {}
        if c.get("status") == "done" and t.get("samples_per_second"):
            groups.setdefault(f"{c['task']}/{method_of(c)}", []).append(c)
    out: dict[str, dict[str, Any]] = {}
    for key in sorted(groups):
        cs = groups[key]
        figs = {
            "samples_per_s": [c["train"]["samples_per_second"] for c in cs],
            "setup_s": [c["train"].get("setup_seconds") for c in cs],
            "fit_s": [c["train"].get("fit_seconds") for c in cs],
            "wall_s": [c.get("wall_seconds") for c in cs],
        }
        row: dict[str, Any] = {"cells": len(cs), "seeds": sorted(int(c["seed"]) for c in cs)}
        for name, xs in figs.items():
            xs = [float(x) for x in xs if x is not None]
            if xs:
                row[name] = {"median": statistics.median(xs), "min": min(xs), "max": max(xs)}
        out[key] = row
    for key, row in out.items():
        base = out.get(f"{key.split('/')[0]}/act")
        if base is not None:
            row["samples_per_s_over_act"] = row["samples_per_s"]["median"] / base["samples_per_s"]["median"]
    return out


def costs_markdown(costs: Mapping[str, Mapping[str, Any]]) -> str:
    """`cell_costs` as a Markdown table, with how to read its ranges."""
    lines = [
        "# Cost of each method's cells, as trained (medians over cells; min-max in brackets)",
        "",
        "| task | method | cells | training samples/s | × act | set-up (min) | wall per cell (min) |",
        "|---|---|---|---|---|---|---|",
    ]

    def rng(f: Mapping[str, float] | None, scale: float = 1.0, fmt: str = ".0f") -> str:
        if f is None:
            return "-"
        if f["min"] == f["max"]:
            return f"{f['median'] / scale:{fmt}}"
        return f"{f['median'] / scale:{fmt}} ({f['min'] / scale:{fmt}}-{f['max'] / scale:{fmt}})"

    for key, r in costs.items():
        task, method = key.split("/", 1)
        ratio = r.get("samples_per_s_over_act")
        lines.append(
            f"| {task} | `{method}` | {r['cells']} | {rng(r.get('samples_per_s'))} | "
            f"{'-' if ratio is None else f'{ratio:.2f}'} | {rng(r.get('setup_s'), 60, '.1f')} | "
            f"{rng(r.get('wall_s'), 60, '.1f')} |"
        )
    lines += [
        "",
        "Measured by each cell on its own run (`result.json`'s `train` and `wall_seconds`); a cell that",
        "shared the CPU with another job reads slow, so the ranges show the machine's noise, the medians",
        "what to plan with. Set-up is building the frozen trunks' feature cache: the first cell of a",
        "dataset and trunk pays it, later seeds reuse it (near 0).",
    ]
    return "\n".join(lines) + "\n"


def ablation_counts(dirs: Sequence[Path]) -> list[dict[str, Any]]:
    """One row per (task, method, training seed, ablated cameras) of the cells of sweep folders `dirs`
    that were also evaluated under feature ablation: {view: [successes, n]} plain and ablated. A table
    JSON in `dirs` (an archive of cells whose folders are gone) contributes the rows of the
    `<stem>.ablation.json` beside it, if any (rows archived without a task are the cube's)."""
    rows: list[dict[str, Any]] = []
    seen: set[tuple] = set()  # (task, method, seed, ablate): earlier sources win, as in load_cells

    def take(row: dict[str, Any]) -> None:
        row = {"task": "transfer_cube", **row}
        key = (row["task"], row["method"], row["seed"], row["ablate"])
        if key not in seen:
            seen.add(key)
            rows.append(row)

    for d in dirs:
        if not d.is_dir():  # a table JSON keeps no evaluation folders; its archived rows lie beside it
            side = d.with_name(f"{d.stem}.ablation.json")
            for row in read_json(side) if side.is_file() else []:
                take(row)
            continue
        for c in load_cells(d):
            if c.get("status") != "done":
                continue
            ev = d / c["cell_dir"] / "eval"
            for ab in sorted(ev.glob("ablate-*")):
                row = {"task": c["task"], "method": method_of(c), "seed": c.get("seed"),
                       "ablate": ab.name[len("ablate-"):], "plain": {}, "ablated": {}}  # fmt: skip
                for view in ("same", *SHIFTED):
                    for key, base in (("plain", ev), ("ablated", ab)):
                        m = base / view / "metrics.json"
                        if m.is_file():
                            r = read_json(m)
                            row[key][view] = [r["successes"], r["n"]]
                if row["ablated"]:
                    take(row)
    # the cube first, then the other tasks
    return sorted(
        rows, key=lambda r: (r["task"] != "transfer_cube", r["task"], r["method"], r["seed"], r["ablate"])
    )


def ablation_counts_markdown(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The lines of a Markdown section of `ablation_counts` rows, one table per task (none without rows)."""
    if not rows:
        return []
    out = ["", "## Feature ablation: does the policy use its exocentric camera?", "",
           "The cell's exocentric trunk features replaced by their training mean at every query "
           "(`python -m vil.eval run_dir=<cell> viewpoints=[same,symmetric,novel] ablate=[exocentric]`), "
           "successes of the same evaluation seeds, plain → ablated. A policy that ignores the camera "
           "keeps its figures; one that relies on it drops."]  # fmt: skip

    def cell(r, v):
        a, b = r["plain"].get(v), r["ablated"].get(v)
        fmt = lambda x: f"{x[0]}/{x[1]}" if x else "—"  # noqa: E731
        return f"{fmt(a)} → {fmt(b)}"

    task = None
    for r in rows:
        if r["task"] != task:
            task = r["task"]
            out += ["", f"### {'cube' if task == 'transfer_cube' else task}", "",
                    "| method | training seed | ablated | same | symmetric | novel |", "|---|---|---|---|---|---|"]  # fmt: skip
        out.append(f"| `{r['method']}` | {r['seed']} | {r['ablate']} | "
                   + " | ".join(cell(r, v) for v in ("same", *SHIFTED)) + " |")  # fmt: skip
    return out


def update_archive(table_json: Path, ablation_json: Path, archive: Path) -> None:
    """Copy a report's merged table JSON (every cell's record) and its ablation rows (`ablation_counts`)
    to `archive` and `<archive stem>.ablation.json` beside it, atomically; refuses to shrink the
    archive (a cell in it but not in the table means the archive was not among the report's sources)."""
    if archive.is_file():
        key = lambda c: (method_of(c), c["task"], c["seed"])  # noqa: E731
        lost = {key(c) for c in load_cells(archive)} - {key(c) for c in load_cells(table_json)}
        if lost:
            raise ValueError(f"--update-archive would drop archived cells {sorted(lost)}: include {archive} "
                             "among the report's sources")  # fmt: skip
    archive.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(archive, table_json.read_text())
    atomic_write_text(archive.with_name(f"{archive.stem}.ablation.json"), ablation_json.read_text())
