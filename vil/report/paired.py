"""Per-trial records of cell folders, paired on their evaluation seeds, for the studies' reports.
An evaluation's `metrics.json` keeps each trial's outcome with its seed, so two evaluations on the same
seeds pair up trial by trial and vil.evaluate.stats.compare_cells tests the pairs (exact McNemar).
Records are read from cell folders (`<cell>/eval/<view>/`, `<cell>/eval/ablate-<slots>/<view>/`,
`<cell>/eval/grid/<point>/`), written into a report's own JSON (`write_ablation`, `write_grid`) and read
back (`archived`, `merge`), so they outlive a lost outputs/ folder, a live record winning over an
archived one. It offers `compare` / `bounded_verdict` (method against method, a pre-registered rule's
verdict), the `ablation_*` functions (a policy against its own feature ablation) and the `grid_*` ones
(success per grid point), each with its markdown."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vil.core.io import atomic_write_json, atomic_write_text, read_json
from vil.evaluate.metrics import wilson
from vil.evaluate.stats import compare_cells
from vil.report.pooled import SHIFTED
from vil.table import TASKS, VIEWS, method_of

AXES = ("azimuth", "elevation", "distance")  # the grid's axes, in the order its tables list them
NOT_RUN = "not run"


@dataclass(frozen=True)
class Plan:
    """What a study's protocol runs, so that its tables show what was not run as such."""

    methods: tuple[str, ...]  # compared side by side: listed in every ablation and grid table
    seeds: tuple[int, ...]  # the protocol's training seeds: listed in every ablation row
    grid_seeds: tuple[int, ...]  # the training seeds whose grid the protocol runs (on the first task)
    prefix: str = ""  # only cell folders of methods named so are read (a sweep folder holds others)
    tasks: tuple[str, ...] = TASKS  # in this order; the first always gets a grid table
    ablation_kind: str = "ablation"  # the `kind` of the report's archive JSONs (see `archived`)
    grid_kind: str = "grid"


def compare(cells: Sequence[dict[str, Any]], task: str, a: str, b: str, views=SHIFTED) -> dict[str, Any]:
    """Method a against b on `views` pooled: paired McNemar over every shared training and evaluation seed."""
    done = [c for c in cells if c["status"] == "done" and c["task"] == task]
    ca, cb = [c for c in done if method_of(c) == a], [c for c in done if method_of(c) == b]
    if not ca or not cb:
        return {"status": "missing", "have": {a: len(ca), b: len(cb)}}
    t = compare_cells(ca, cb, views)
    if t is None:
        return {"status": "unpaired", "why": "per-trial outcomes missing or evaluation seeds differ"}
    return {
        "status": "ok",
        "seeds": t["seeds"],
        "n_pairs": t["n"],
        "rate_a": 100 * t["rate_a"],
        "rate_b": 100 * t["rate_b"],
        "diff": 100 * t["diff"],
        "a_only": t["a_only"],
        "b_only": t["b_only"],
        "p": t["p"],
        "detectable_80": None if t["detectable_80"] is None else 100 * t["detectable_80"],
    }


def bounded_verdict(c: dict[str, Any], support: float, refute: float) -> str:
    """A pre-registered rule on a `compare` record: supported when a - b >= `support` points with
    p < 0.05, refuted when a - b < `refute` points, else undecided; pending without paired trials."""
    if c["status"] != "ok":
        return f"pending ({c['status']})"
    if c["diff"] >= support and c["p"] < 0.05:
        return "supported"
    if c["diff"] < refute:
        return "refuted"
    return "undecided"


def _read(path: Path) -> dict[str, Any] | None:
    """A metrics/summary JSON, or None when absent or being written (evaluations write atomically)."""
    try:
        return read_json(path)
    except (OSError, ValueError):
        return None


def _seed_list(proto: Any, n: int) -> list[int] | None:
    """The evaluation seeds of n trials from a protocol's `seeds` ([first, last] or the full list)."""
    if isinstance(proto, list) and len(proto) == n:
        return [int(x) for x in proto]
    if isinstance(proto, list) and len(proto) == 2 and proto[1] - proto[0] + 1 == n:
        return list(range(int(proto[0]), int(proto[1]) + 1))
    return None


def trials(res: dict[str, Any], where: Path | str = "?") -> dict[str, Any]:
    """n, successes and the per-trial outcomes (in evaluation-seed order, with those seeds) of one
    evaluation's metrics.json: its `outcomes` where it has them, else its `episodes` sorted by seed."""
    n, k = int(res.get("n") or 0), int(res.get("successes") or 0)
    rec: dict[str, Any] = {"n": n, "successes": k, "outcomes": None, "seeds": None}
    if res.get("refused"):  # a grid point from which the camera cannot see the scene
        return {**rec, "refused": str(res["refused"])}
    if res.get("outcomes") is not None and len(res["outcomes"]) == n:
        rec["outcomes"] = [int(bool(x)) for x in res["outcomes"]]
        rec["seeds"] = _seed_list((res.get("protocol") or {}).get("seeds"), n)
    elif res.get("episodes") and len(res["episodes"]) == n:
        eps = sorted(res["episodes"], key=lambda e: e["seed"])
        rec["outcomes"] = [int(bool(e["success"])) for e in eps]
        rec["seeds"] = [int(e["seed"]) for e in eps]
    if rec["outcomes"] is not None and sum(rec["outcomes"]) != k:
        raise ValueError(f"{where}: {k} successes but {sum(rec['outcomes'])} successful trials")
    return rec


def _cell_id(cell: Path) -> tuple[str, str, int] | None:
    """(method, task, training seed) of a sweep cell folder (`experiment=...,seed=...,task=...`), else
    of its first evaluation's metrics.json; None for a folder that is not a cell."""
    kv = dict(part.split("=", 1) for part in cell.name.split(",") if "=" in part)
    kv = {k.lstrip("+~"): v for k, v in kv.items()}
    if {"experiment", "task", "seed"} <= set(kv) and kv["seed"].isdigit():
        mech = kv.get("mechanism")
        method = kv["experiment"] + (f"+{mech}" if mech and mech != "none" else "")
        return method, kv["task"], int(kv["seed"])
    for m in sorted((cell / "eval").rglob("metrics.json")):
        r = _read(m)
        if r and r.get("experiment") and r.get("task") and r.get("train_seed") is not None:
            return str(r["experiment"]), str(r["task"]), int(r["train_seed"])
    return None


def _cells(sweeps: Iterable[Path], prefix: str) -> Iterable[tuple[str, tuple[str, str, int], Path]]:
    """(cell_dir as the tables name it, id, folder) of the cells of methods named `prefix*` in live sweeps."""
    for sweep in sweeps:
        for cell in sorted(p for p in sweep.iterdir() if p.is_dir() and (p / "eval").is_dir()):
            ident = _cell_id(cell)
            if ident is not None and ident[0].startswith(prefix):
                yield f"{sweep.name}/{cell.name}", ident, cell


def live_ablation(sweeps: Iterable[Path], plan: Plan) -> dict[tuple, dict[str, Any]]:
    """(method, task, seed, view) -> record of the normal evaluation and every `ablate-<slots>` one."""
    out: dict[tuple, dict[str, Any]] = {}
    for cell_dir, (method, task, seed), cell in _cells(sweeps, plan.prefix):
        ev = cell / "eval"
        abl = {d.name.removeprefix("ablate-"): d for d in sorted(ev.glob("ablate-*")) if d.is_dir()}
        views = list(VIEWS) + sorted(
            {m.parent.name for d in abl.values() for m in d.glob("*/metrics.json")} - set(VIEWS)
        )
        for v in views:
            normal = _read(ev / v / "metrics.json")
            ablated = {s: r for s, d in abl.items() if (r := _read(d / v / "metrics.json")) is not None}
            if normal is None and not ablated:
                continue
            key = (method, task, seed, v)
            if key in out:  # the first source has it (as vil.table.merge_sources)
                continue
            out[key] = {
                "method": method,
                "task": task,
                "seed": seed,
                "view": v,
                "cell_dir": cell_dir,
                "normal": None if normal is None else trials(normal, ev / v),
                "ablated": {s: trials(r, abl[s] / v) for s, r in ablated.items()},
            }
    return out


def live_grids(sweeps: Iterable[Path], plan: Plan) -> dict[tuple, dict[str, Any]]:
    """(method, task, seed) -> that policy's grid: its summary and per-point records."""
    from vil.evaluate.conditions import grid_summary

    out: dict[tuple, dict[str, Any]] = {}
    for cell_dir, (method, task, seed), cell in _cells(sweeps, plan.prefix):
        gdir = cell / "eval" / "grid"
        points = {}
        for m in sorted(gdir.glob("*/metrics.json")):
            r = _read(m)
            if r is None or not r.get("grid"):
                continue
            t = trials(r, m.parent)
            rate = r.get("success_rate")
            if rate is None and not t.get("refused") and t["n"]:
                rate = t["successes"] / t["n"]
            wil = r.get("wilson95") or (None if rate is None else list(wilson(t["successes"], t["n"])))
            points[m.parent.name] = {
                **t,
                "axis": r["grid"]["axis"],
                "offset": float(r["grid"]["offset"]),
                "success_rate": rate,
                "wilson95": wil,
            }
        if not points or (method, task, seed) in out:
            continue
        summary = _read(gdir / "summary.json")
        if summary is None:  # the points are in, their summary not (yet): the same function writes it
            summary = grid_summary(
                {k: _for_plot(p) for k, p in points.items() if p["success_rate"] is not None}
            )
        out[(method, task, seed)] = {
            "method": method,
            "task": task,
            "seed": seed,
            "cell_dir": cell_dir,
            "summary": summary,
            "points": points,
        }
    return out


def _for_plot(p: dict[str, Any]) -> dict[str, Any]:
    """A grid point record in the shape vil.core.plots.plot_grid / grid_summary read."""
    return {
        "grid": {"axis": p["axis"], "offset": p["offset"]},
        "success_rate": p["success_rate"],
        "wilson95": p["wilson95"],
    }


def archived(path: Path, plan: Plan) -> tuple[str | None, dict[tuple, dict[str, Any]]]:
    """(kind, records by key) of an ablation.json / grid.json `write_ablation` / `write_grid` wrote
    under `plan`; (None, {}) for any other file (a cell source)."""
    d = _read(path) if path.is_file() and path.suffix == ".json" else None
    if not isinstance(d, dict) or d.get("kind") not in (plan.ablation_kind, plan.grid_kind):
        return None, {}
    if d["kind"] == plan.ablation_kind:
        return plan.ablation_kind, {(r["method"], r["task"], r["seed"], r["view"]): r for r in d["records"]}
    return plan.grid_kind, {(g["method"], g["task"], g["seed"]): g for g in d["grids"]}


def merge(live: dict[tuple, dict], archives: Sequence[dict[tuple, dict]]) -> dict[tuple, dict]:
    """Live records, then what the archives hold that no live folder has (the first archive first)."""
    out = {k: {**r, "source": "live"} for k, r in live.items()}
    for arch in archives:
        for k, r in arch.items():
            out.setdefault(k, {**r, "source": "archive"})
    return out


def _frac(t: dict[str, Any] | None) -> str:
    return NOT_RUN if t is None else f"{t['successes']}/{t['n']}"


def ablation_rows(records: dict[tuple, dict[str, Any]], plan: Plan) -> list[dict[str, Any]]:
    """One row per (method, task, ablated slots, view) of the plan's methods and tasks plus any found:
    successes / n normal and ablated pooled over the training seeds that have both, per-seed values, and
    the exact McNemar of normal against ablated on those paired trials (`compare_cells`)."""
    found = list(records.values())
    pairs = list(
        dict.fromkeys(
            [(m, t) for t in plan.tasks for m in plan.methods] + [(r["method"], r["task"]) for r in found]
        )
    )
    slots_all = sorted({s for r in found for s in r["ablated"]}) or [None]
    views = list(VIEWS) + sorted({r["view"] for r in found} - set(VIEWS))
    rows = []
    for method, task in pairs:
        for slots in slots_all:
            for v in views:
                mine = {
                    r["seed"]: r for r in found if (r["method"], r["task"], r["view"]) == (method, task, v)
                }
                per_seed = {}
                for s in sorted(set(plan.seeds) | set(mine)):
                    r = mine.get(s)
                    per_seed[s] = {
                        "normal": None if r is None else r["normal"],
                        "ablated": None if r is None or slots is None else r["ablated"].get(slots),
                        "source": None if r is None else r["source"],
                    }
                paired = [s for s, x in per_seed.items() if x["normal"] and x["ablated"]]
                row: dict[str, Any] = {
                    "method": method,
                    "task": task,
                    "slots": slots,
                    "view": v,
                    "seeds": paired,
                    "per_seed": {
                        str(s): {"normal": _frac(x["normal"]), "ablated": _frac(x["ablated"])}
                        for s, x in per_seed.items()
                    },
                    "from_archive": sorted(s for s, x in per_seed.items() if x["source"] == "archive"),
                }
                rows.append(
                    _paired_ablation(row, per_seed, paired, v) if paired else {**row, "status": NOT_RUN}
                )
    return rows


def _paired_ablation(
    row: dict[str, Any], per_seed: dict[int, dict[str, Any]], paired: list[int], v: str
) -> dict[str, Any]:
    """An ablation row completed from the training seeds `paired` that have both evaluations: pooled
    counts, and McNemar where both sides kept per-trial outcomes on the same evaluation seeds."""
    kn = sum(per_seed[s]["normal"]["successes"] for s in paired)
    nn = sum(per_seed[s]["normal"]["n"] for s in paired)
    ka = sum(per_seed[s]["ablated"]["successes"] for s in paired)
    na = sum(per_seed[s]["ablated"]["n"] for s in paired)
    row = {**row, "normal_successes": kn, "normal_n": nn, "ablated_successes": ka, "ablated_n": na}
    row.update(normal_rate=100 * kn / nn, ablated_rate=100 * ka / na)
    side = [(per_seed[s]["normal"], per_seed[s]["ablated"]) for s in paired]
    t = None
    if all(a["seeds"] is not None and b["seeds"] is not None for a, b in side):
        cells_n = [{"seed": s, "eval": {v: per_seed[s]["normal"]}} for s in paired]
        cells_a = [{"seed": s, "eval": {v: per_seed[s]["ablated"]}} for s in paired]
        t = compare_cells(cells_n, cells_a, [v])
    if t is None:
        return {**row, "status": "unpaired", "why": "per-trial outcomes missing or evaluation seeds differ"}
    return {
        **row,
        "status": "ok",
        "n_pairs": t["n"],
        "diff": 100 * t["diff"],
        "normal_only": t["a_only"],
        "ablated_only": t["b_only"],
        "p": t["p"],
        "detectable_80": None if t["detectable_80"] is None else 100 * t["detectable_80"],
    }


def ablation_markdown(rows: list[dict[str, Any]]) -> str:
    seeds = sorted({int(s) for r in rows for s in r["per_seed"]})
    lines = [
        "# Feature ablation: the exocentric camera's features replaced by their training mean",
        "",
        "`python -m vil.eval ... 'ablate=[exocentric]'` (folder `eval/ablate-<slots>/`, the exocentric camera's "
        "slot) against the normal evaluation of the same policy on the same evaluation seeds. Pooled = summed "
        "over the training seeds that have both evaluations (column *paired seeds*); normal − ablated in "
        "points; exact McNemar p on those paired trials (`vil.evaluate.stats.compare_cells`), with the "
        "smallest difference the design detects at 80 % power. Per seed: normal → ablated successes / trials. "
        f"'{NOT_RUN}': no such evaluation was found, live or archived.",
        "",
        "| method | task | view | ablated slot | paired seeds | normal | ablated | normal − ablated | "
        "normal only / ablated only | McNemar p | detectable at 80 % | "
        + " | ".join(f"seed {s}" for s in seeds)
        + " |",
        "|---" * (11 + len(seeds)) + "|",
    ]
    restored = set()
    for r in rows:
        per = [
            NOT_RUN
            if (x := r["per_seed"].get(str(s))) is None or x["normal"] == x["ablated"] == NOT_RUN
            else f"{x['normal']} → {x['ablated']}"
            for s in seeds
        ]
        slot = f"`{r['slots']}`" if r["slots"] else NOT_RUN
        head = f"| {r['method']} | {r['task']} | {r['view']} | {slot} |"
        restored |= {(r["method"], r["task"], s) for s in r["from_archive"]}
        if r["status"] == NOT_RUN:
            normal = (
                "see per seed" if any(x["normal"] != NOT_RUN for x in r["per_seed"].values()) else NOT_RUN
            )
            lines.append(f"{head} none | {normal} | {NOT_RUN} | | | | | " + " | ".join(per) + " |")
            continue
        pooled = (
            f" {r['seeds']} | {r['normal_successes']}/{r['normal_n']} ({r['normal_rate']:.1f} %) | "
            f"{r['ablated_successes']}/{r['ablated_n']} ({r['ablated_rate']:.1f} %) |"
        )
        if r["status"] != "ok":
            lines.append(f"{head}{pooled} {r['normal_rate'] - r['ablated_rate']:+.1f} | unpaired | "
                         f"{r['why']} | | " + " | ".join(per) + " |")  # fmt: skip
            continue
        det = "n/a" if r["detectable_80"] is None else f"{r['detectable_80']:.1f}"
        lines.append(
            f"{head}{pooled} {r['diff']:+.1f} | {r['normal_only']} / {r['ablated_only']} | {r['p']:.3g} | "
            f"{det} | " + " | ".join(per) + " |"
        )
    if restored:
        lines += ["", "Restored from the archive (`ablation.json`; their live folders are gone): "
                  + ", ".join(f"{m} {t} seed {s}" for m, t, s in sorted(restored)) + "."]  # fmt: skip
    return "\n".join(lines) + "\n"


def _point_text(p: dict[str, Any] | None) -> str:
    if p is None:
        return NOT_RUN
    if p.get("refused"):
        return "refused (the camera cannot see the scene)"
    return f"{p['successes']}/{p['n']} ({100 * p['success_rate']:.0f} %)"


def _offset_text(axis: str, off: float) -> str:
    return f"{100 * off:+.0f} %" if axis == "distance" else f"{off:+g}°" if off else "0°"


def grid_tables(grids: dict[tuple, dict[str, Any]], plan: Plan) -> list[dict[str, Any]]:
    """One table per (task, training seed): success per grid point, the plan's methods side by side
    (the first task at the plan's grid seeds always; other tasks and seeds where a grid was run)."""
    found = list(grids.values())
    tasks = [t for t in plan.tasks if t == plan.tasks[0] or any(g["task"] == t for g in found)]
    tasks += sorted({g["task"] for g in found} - set(tasks))
    tables = []
    for task in tasks:
        for seed in sorted(set(plan.grid_seeds) | {g["seed"] for g in found if g["task"] == task}):
            methods = list(plan.methods) + sorted(
                {g["method"] for g in found if (g["task"], g["seed"]) == (task, seed)} - set(plan.methods)
            )
            mine = {m: grids.get((m, task, seed)) for m in methods}
            pts = {  # every point any of them ran, by axis then offset
                (AXES.index(p["axis"]) if p["axis"] in AXES else len(AXES), p["offset"], label): p["axis"]
                for g in mine.values()
                if g
                for label, p in g["points"].items()
            }
            rows = []
            for (_, off, label), axis in sorted(pts.items()):
                cols = {m: (g["points"].get(label) if g else None) for m, g in mine.items()}
                rows.append(
                    {
                        "point": label,
                        "axis": axis,
                        "offset": off,
                        **{
                            m: None
                            if p is None
                            else {k: p.get(k) for k in ("n", "successes", "success_rate", "refused")}
                            for m, p in cols.items()
                        },
                    }
                )
            summaries = {m: (g["summary"] if g else None) for m, g in mine.items()}
            trials_per = sorted({p["n"] for g in mine.values() if g for p in g["points"].values() if p["n"]})
            tables.append(
                {
                    "task": task,
                    "seed": seed,
                    "methods": methods,
                    "trials_per_point": trials_per,
                    "rows": rows,
                    "summary": summaries,
                    "from_archive": sorted(m for m, g in mine.items() if g and g.get("source") == "archive"),
                }
            )
    return tables


def grid_markdown(tables: list[dict[str, Any]]) -> str:
    lines = [
        "# Viewpoint grid: success per camera offset from the training view",
        "",
        "`python -m vil.eval ... 'viewpoints=[grid]'` (folder `eval/grid/`): the exocentric camera moved "
        "along one axis at a time (azimuth and elevation in degrees around the target, distance as a share "
        "of the training distance), successes / trials per point. AUC: area under the success-vs-azimuth "
        "curve over the span evaluated, divided by that span (1 = full success everywhere). "
        f"'{NOT_RUN}': no such evaluation was found, live or archived. Figure: `grid.png`.",
    ]

    def side(v):
        return "never (within the grid)" if v is None else f"{v:+g}°"

    for t in tables:
        ms = t["methods"]
        n = ", ".join(map(str, t["trials_per_point"])) or "?"
        lines += ["", f"## {t['task']}, training seed {t['seed']} ({n} trials per point)", ""]
        lines += ["| point | axis | offset | " + " | ".join(f"`{m}`" for m in ms) + " |",
                  "|---" * (3 + len(ms)) + "|"]  # fmt: skip
        if not t["rows"]:
            lines.append("| (any) | | | " + " | ".join(NOT_RUN for _ in ms) + " |")
        for r in t["rows"]:
            lines.append(
                f"| {r['point']} | {r['axis']} | {_offset_text(r['axis'], r['offset'])} | "
                + " | ".join(_point_text(r[m]) for m in ms)
                + " |"
            )
        sm = t["summary"]
        lines.append(
            "| AUC (azimuth) | | | "
            + " | ".join(
                NOT_RUN if sm[m] is None or "auc" not in sm[m] else f"{sm[m]['auc']:.3f}" for m in ms
            )
            + " |"
        )
        for s in ("negative", "positive"):
            lines.append(
                f"| first azimuth below 50 %, {s} side | | | "
                + " | ".join(NOT_RUN if sm[m] is None else side(sm[m].get(f"first_below_{s}")) for m in ms)
                + " |"
            )
        if t["from_archive"]:
            lines.append(f"\nRestored from the archive (`grid.json`): {', '.join(t['from_archive'])}.")
    return "\n".join(lines) + "\n"


def write_ablation(records: dict[tuple, dict[str, Any]], out: Path, plan: Plan) -> list[dict[str, Any]]:
    """`out`/ablation.json (the rows and every record, read back by `archived`) and ablation.md."""
    rows = ablation_rows(records, plan)
    keep = [{k: v for k, v in r.items() if k != "source"} for _, r in sorted(records.items())]
    atomic_write_json(
        out / "ablation.json", {"kind": plan.ablation_kind, "rows": rows, "records": keep}, indent=1
    )
    atomic_write_text(out / "ablation.md", ablation_markdown(rows))
    return rows


def write_grid(grids: dict[tuple, dict[str, Any]], out: Path, plan: Plan) -> list[dict[str, Any]]:
    """`out`/grid.json (the tables and every grid, read back by `archived`), grid.md and grid.png."""
    from vil.core.plots import plot_grid

    tables = grid_tables(grids, plan)
    keep = [{k: v for k, v in g.items() if k != "source"} for _, g in sorted(grids.items())]
    atomic_write_json(out / "grid.json", {"kind": plan.grid_kind, "tables": tables, "grids": keep}, indent=1)
    atomic_write_text(out / "grid.md", grid_markdown(tables))
    series = {
        f"{g['method']} {g['task']} seed{g['seed']}": (
            g["summary"],
            {k: _for_plot(p) for k, p in g["points"].items() if p["success_rate"] is not None},
        )
        for _, g in sorted(
            grids.items(), key=lambda kv: (plan.tasks.index(kv[0][1]) if kv[0][1] in plan.tasks else 9, kv[0])
        )
    }
    if series:
        plot_grid(series, out / "grid.png")
    return tables
