"""`make slurm-check`: vil's SLURM path submitted for real, to a one-node cluster of this host.

    .venv/bin/python experiments/slurm/check.py [--work outputs/slurm_check] [--json FILE] [--keep-up]

The cluster is experiments/slurm/cluster.sh's (Debian 12's SLURM 22.05 with munge, slurmdbd on a
private MariaDB for sacct; one node named after this host, as `slurmd -C` describes it): started when
it is not up, and stopped at the end if this script started it (--keep-up leaves it running). Every
run below is `python -m vil.sweep -m +sweep=table1 preset=smoke hydra/launcher=slurm_cpu threads=1`
(conf/hydra/launcher/slurm_cpu.yaml: no GPU asked for, one CPU per task), the sweep's cells are SLURM
jobs that submitit submits with sbatch and starts with srun, on the smoke data set (transfer_cube,
recorded here; no insertion data):
  1. Table I: act and act_ego_only x transfer_cube and insertion, four cells as one job array. The
     table the sweep's callback writes from the cells' result.json: the cube cells `ok` (act on all
     three views, act_ego_only on `same`), each cell's job id in sacct.
  2. Cancel and resume: act_ego_only on the cube for 300 steps (a checkpoint every 20) is cancelled
     with `scancel` once its first checkpoint exists. The sweep fails (submitit: CANCELLED), the cell
     has a checkpoint and neither policy.pt nor result.json. The same command again resumes it from
     that checkpoint (metrics.json `resumed_from`, two fit attempts) while the same cell runs
     uninterrupted in another folder; the two final policy.pt state dicts must be equal tensor by
     tensor (torch.equal, same keys, dtypes, shapes). A third run of the command skips the finished
     cell (`done before, skipped`; policy.pt and result.json untouched).
  3. A failed cell: the insertion cells of 1 compose, start, and fail inside their job (no data
     there): result.json `failed` with the error, the table `failed` on their rows, their jobs
     COMPLETED (a failing cell records its error and returns, so the other cells finish).
  4. DDP: act on the cube, 30 steps of global batch 8 in fp32, as a 2-task job (trainer.devices=2
     trainer.strategy=ddp trainer.accelerator=cpu: tasks_per_node 2, gloo, Lightning's
     SLURMEnvironment) against the same cell as one task; checked as tests/models/test_ddp.py checks
     the local launch: world sizes 2 and 1, the ranks' weights bit-identical, 30 steps each, val/l1
     within 5 %, rank 0 alone writing the run.
Exit status 0 when every check passes, 1 otherwise; the figures go to --json as one record.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from vil.core.io import atomic_write_text  # noqa: E402  (after the checkout is on the path)

CLUSTER = ROOT / "experiments" / "slurm" / "cluster.sh"
SWEEP = ["-m", "vil.sweep", "-m", "+sweep=table1", "preset=smoke", "hydra/launcher=slurm_cpu", "threads=1",
         "trainer.progress=false"]  # fmt: skip
TABLE = ["experiment=act,act_ego_only", "task=transfer_cube,insertion"]
RESUME = ["experiment=act_ego_only", "task=transfer_cube", "trainer.max_steps=300", "trainer.ckpt_every=20"]
DDP = ["experiment=act", "task=transfer_cube", "trainer.accelerator=cpu", "trainer.precision=32-true",
       "trainer.max_steps=30", "trainer.batch_size=8", "trainer.steps_per_epoch=15", "trainer.ckpt_every=15",
       "sweep.conditions=[same]"]  # fmt: skip
SWEEP_TIMEOUT = 900


class Check:
    """Named pass/fail results, printed as they come and summed up at the end."""

    def __init__(self) -> None:
        self.results: list[tuple[str, bool, str]] = []

    def __call__(self, name: str, ok: bool, detail: Any = "") -> bool:
        self.results.append((name, bool(ok), str(detail)))
        print(f"  [{'ok' if ok else 'FAIL'}] {name}" + (f": {detail}" if detail != "" else ""))
        return bool(ok)

    @property
    def passed(self) -> bool:
        return bool(self.results) and all(ok for _, ok, _ in self.results)


def section(title: str) -> None:
    print(f"\n== {title}", flush=True)


class Runner:
    def __init__(self, work: Path, env: dict[str, str]) -> None:
        self.work, self.env = work, env
        self.logs = work / "logs"
        self.logs.mkdir(parents=True, exist_ok=True)

    def slurm(self, *cmd: str, check: bool = True) -> str:
        p = subprocess.run(list(cmd), env=self.env, capture_output=True, text=True, timeout=120)
        if check and p.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)}: exit {p.returncode}: {p.stderr.strip()}")
        return p.stdout

    def sweep(self, name: str, out: str, *overrides: str) -> subprocess.Popen:
        """A sweep in the background, its console in logs/<name>.log."""
        cmd = [sys.executable, *SWEEP, f"paths.root_dir={self.work / 'root'}",
               f"paths.output_dir={self.work / out}", *overrides]  # fmt: skip
        log = open(self.logs / f"{name}.log", "w")  # noqa: SIM115 (closed in finish)
        log.write("$ " + " ".join(cmd) + "\n")
        log.flush()
        p = subprocess.Popen(cmd, cwd=ROOT, env=self.env, stdout=log, stderr=subprocess.STDOUT, text=True)
        p.log_name = name  # type: ignore[attr-defined]
        p.log_file = log  # type: ignore[attr-defined]
        return p

    def finish(self, p: subprocess.Popen, timeout: float = SWEEP_TIMEOUT) -> tuple[int, str]:
        try:
            rc = p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            rc = p.wait()
        p.log_file.close()  # type: ignore[attr-defined]
        return rc, (self.logs / f"{p.log_name}.log").read_text()  # type: ignore[attr-defined]

    def run(self, name: str, out: str, *overrides: str) -> tuple[int, str]:
        return self.finish(self.sweep(name, out, *overrides))

    def sacct(self, jobs: list[str]) -> dict[str, dict[str, str]]:
        """JobID -> State, Elapsed, ExitCode, NTasks of each step, MaxRSS (largest over its steps)."""
        if not jobs:
            return {}
        out = self.slurm("sacct", "-n", "-P", "-o", "JobID,State,Elapsed,ExitCode,NTasks,MaxRSS",
                         *[a for j in jobs for a in ("-j", j)])  # fmt: skip
        info: dict[str, dict[str, str]] = {}
        for line in out.splitlines():
            jid, state, elapsed, code, ntasks, rss = (line.split("|") + [""] * 6)[:6]
            job, _, step = jid.partition(".")
            rec = info.setdefault(job, {"max_rss": "", "steps": {}})
            if not step:
                rec.update(state=state, elapsed=elapsed, exit_code=code)
            else:
                rec["steps"][step] = {"state": state, "ntasks": ntasks}
            if rss and _kib(rss) > _kib(rec["max_rss"] or "0"):
                rec["max_rss"] = rss
        return info


def _kib(rss: str) -> float:
    m = re.match(r"([\d.]+)([KMGT]?)", rss)
    if not m:
        return 0.0
    return float(m.group(1)) * {"": 1 / 1024, "K": 1, "M": 1024, "G": 1024**2, "T": 1024**3}[m.group(2)]


def _gib(rss: str) -> str:
    return f"{_kib(rss) / 1024**2:.2f} GiB" if rss else "-"


def tail(text: str, n: int = 25) -> str:
    return "\n".join("      " + ln for ln in text.strip().splitlines()[-n:])


def cells_of(sweep: Path) -> dict[str, dict[str, Any]]:
    return {f.parent.name: json.loads(f.read_text()) for f in sorted(sweep.glob("*/result.json"))}


# ------------------------------------------------------------------------------------ the checks
def check_table(r: Runner, ck: Check, rec: dict[str, Any]) -> None:
    section("1. a smoke Table I sweep through hydra/launcher=slurm_cpu (four cells, one job array)")
    t0 = time.perf_counter()
    rc, log = r.run("table", "table", *TABLE)
    rec["table_seconds"] = round(time.perf_counter() - t0, 1)
    sweep = r.work / "table" / "sweeps" / "table1_smoke"
    if not ck("the sweep exits 0", rc == 0, f"exit {rc}, {rec['table_seconds']} s"):
        print(tail(log))
    cells = cells_of(sweep)
    jobs = {name: c.get("slurm_job_id") for name, c in cells.items()}
    acct = r.sacct(sorted({j for j in jobs.values() if j}))
    print(f"  {'cell':<50} {'job':>6} {'sacct state':<12} {'elapsed':>8} {'MaxRSS':>10}  result.json")
    for name, c in cells.items():
        a = acct.get(str(jobs[name]), {})
        print(f"  {name:<50} {jobs[name] or '-':>6} {a.get('state', '-'):<12} {a.get('elapsed', '-'):>8} "
              f"{_gib(a.get('max_rss', '')):>10}  {c['status']}")  # fmt: skip
    rec["table_cells"] = {n: {"job": jobs[n], "status": c["status"], **{k: v for k, v in acct.get(str(jobs[n]), {}).items() if k != "steps"}}
                          for n, c in cells.items()}  # fmt: skip
    ck("four cells, each its own SLURM job (a job array's tasks)",
       len(cells) == 4 and all(jobs.values()) and len(set(jobs.values())) == 4
       and len({str(j).split("_")[0] for j in jobs.values()}) == 1, sorted(jobs.values()))  # fmt: skip
    ck(
        "every job COMPLETED in sacct",
        acct and all(acct.get(str(j), {}).get("state") == "COMPLETED" for j in jobs.values()),
    )
    table_json = sweep / "table1.json"
    if not ck("the sweep's callback wrote the table", table_json.exists(), sweep / "table1.md"):
        return
    rows = json.loads(table_json.read_text())["rows"]
    status = {(x["task"], x["method"], x["view"]): x for x in rows}
    print("  the table (table1.md, the swept methods' rows):")
    part = None
    for line in (sweep / "table1.md").read_text().splitlines():
        part = line[3:].strip() if line.startswith("## ") else part
        if part in ("transfer_cube", "insertion") and (
            line.startswith(("## ", "| method", "|---")) or re.search(r"\(`act(_ego_only)?`\)", line)
        ):
            print("    " + line)
    want = {("act", v): "ok" for v in ("same", "symmetric", "novel")} | {("act_ego_only", "same"): "ok"}
    got = {k: status[("transfer_cube", *k)]["status"] for k in want if ("transfer_cube", *k) in status}
    ck("the cube cells are in the table, evaluated (2 trials a view)", got == want
       and all(status[("transfer_cube", *k)]["trials"] == 2 for k in want), got)  # fmt: skip
    rec["table_rows"] = {
        f"{t}/{m}/{v}": x["status"] for (t, m, v), x in status.items() if m in ("act", "act_ego_only")
    }
    rec["_table_status"] = status
    rec["_table_cells"] = cells
    rec["_table_acct"] = acct


def check_failed(r: Runner, ck: Check, rec: dict[str, Any]) -> None:
    section("3. a cell that fails inside its job (task=insertion composes; its data are not on the cluster)")
    cells, status, acct = (
        rec.pop("_table_cells", {}),
        rec.pop("_table_status", {}),
        rec.pop("_table_acct", {}),
    )
    failed = {n: c for n, c in cells.items() if "task=insertion" in n}
    for name, c in failed.items():
        a = acct.get(str(c.get("slurm_job_id")), {})
        print(f"  {name}: job {c.get('slurm_job_id')} {a.get('state', '?')} (exit {a.get('exit_code', '?')}), "
              f"result.json {c['status']}: {c.get('error', '')[:160]}")  # fmt: skip
    ck("both insertion cells recorded `failed` with the error", len(failed) == 2
       and all(c["status"] == "failed" and "insertion" in c.get("error", "") for c in failed.values()))  # fmt: skip
    ck("their jobs ended normally (COMPLETED): the launcher went on", failed and all(
        acct.get(str(c.get("slurm_job_id")), {}).get("state") == "COMPLETED" for c in failed.values()))  # fmt: skip
    ins = {
        k[1:]: x["status"]
        for k, x in status.items()
        if k[0] == "insertion" and k[1] in ("act", "act_ego_only")
    }
    print(f"  the table's insertion rows: {ins}")
    ck("the table says `failed` on their rows", ins and all(v == "failed" for v in ins.values()), "")
    done = [n for n, c in cells.items() if c["status"] == "done"]
    ck("the other cells finished", len(done) == 2 and all("transfer_cube" in n for n in done), done)
    rec["failed_cells"] = {
        n: {"job": c.get("slurm_job_id"), "error": c.get("error")} for n, c in failed.items()
    }


def _state_dict(path: Path) -> dict[str, Any]:
    import torch

    return torch.load(path, map_location="cpu", weights_only=True)["state_dict"]


def compare_weights(a: Path, b: Path) -> dict[str, Any]:
    import torch

    sa, sb = _state_dict(a), _state_dict(b)
    same = [k for k in sa if k in sb and sa[k].dtype == sb[k].dtype and sa[k].shape == sb[k].shape
            and torch.equal(sa[k], sb[k])]  # fmt: skip
    diff = {k: float((sa[k].double() - sb[k].double()).abs().max()) for k in sa
            if k in sb and sa[k].shape == sb[k].shape and k not in same and sa[k].is_floating_point()}  # fmt: skip
    return {
        "tensors": len(sa),
        "elements": int(sum(v.numel() for v in sa.values())),
        "keys_equal": sorted(sa) == sorted(sb),
        "tensors_equal": len(same),
        "max_abs_diff": max(diff.values(), default=0.0),
    }


def _step(ckpt: Path) -> int:
    import torch

    return int(torch.load(ckpt, map_location="cpu", weights_only=False)["global_step"])


def check_resume(r: Runner, ck: Check, rec: dict[str, Any]) -> None:
    section("2. a cell cancelled mid-training (scancel), the sweep rerun: resumed, bit-identical")
    name = "experiment=act_ego_only,seed=0,task=transfer_cube"
    cell = r.work / "resumed" / "sweeps" / "table1_smoke" / name
    straight = r.work / "uninterrupted" / "sweeps" / "table1_smoke" / name
    p = r.sweep("resume_1", "resumed", *RESUME)
    last, deadline = cell / "checkpoints" / "last.ckpt", time.time() + 600
    while not last.exists() and p.poll() is None and time.time() < deadline:
        time.sleep(0.2)
    subs = sorted((cell.parent / ".submitit").glob("*_submitted.pkl"))
    job = subs[0].name.split("_submitted")[0] if subs else None
    if not ck("the cell's job wrote its first checkpoint", last.exists() and job and p.poll() is None,
              f"job {job}"):  # fmt: skip
        print(tail(r.finish(p, 60)[1]))
        return
    r.slurm("scancel", job)
    print(f"  scancel {job} (training, first checkpoint written)")
    rc, log = r.finish(p, 300)
    acct = r.sacct([job])
    state = acct.get(job, {}).get("state", "?")
    ck("sacct: the job CANCELLED", state.startswith("CANCELLED"), state)
    ck(
        "the sweep ends with an error (submitit: no result, CANCELLED)",
        rc != 0 and "CANCELLED" in log,
        f"exit {rc}",
    )
    step = _step(last) if last.exists() else None
    rec["cancelled"] = {"job": job, "state": state, "checkpoint_step": step}
    ck("the cell stopped mid-training: a checkpoint, no policy.pt, no result.json",
       step is not None and 0 < step < 300 and not (cell / "policy.pt").exists()
       and not (cell / "result.json").exists(), f"last.ckpt at step {step} of 300")  # fmt: skip

    t0 = time.perf_counter()
    again, alone = r.sweep("resume_2", "resumed", *RESUME), r.sweep("uninterrupted", "uninterrupted", *RESUME)
    (rc2, log2), (rc3, log3) = r.finish(again), r.finish(alone)
    rec["resume_seconds"] = round(time.perf_counter() - t0, 1)
    ck("the rerun and an uninterrupted run of the cell exit 0", rc2 == 0 and rc3 == 0, f"exits {rc2}, {rc3}")
    if rc2 or rc3:
        print(tail(log2 if rc2 else log3))
        return
    m2, m3 = (json.loads((c / "metrics.json").read_text()) for c in (cell, straight))
    res2 = json.loads((cell / "result.json").read_text())
    print(f"  resumed: job {m2.get('slurm_job_id')}, from {Path(m2['resumed_from'] or '-').name} (step {step}) "
          f"to step {m2['global_step']}, fit attempts {m2.get('fit_attempts')}; uninterrupted: job "
          f"{m3.get('slurm_job_id')}, step {m3['global_step']}, fit attempts {m3.get('fit_attempts')}")  # fmt: skip
    ck("the rerun resumed from the cancelled run's last checkpoint",
       Path(m2["resumed_from"] or "/").resolve() == last.resolve() and m2.get("fit_attempts") == 2 and m2["global_step"] == 300
       and m3["resumed_from"] is None and m3["global_step"] == 300 and res2["status"] == "done")  # fmt: skip
    cmp = compare_weights(cell / "policy.pt", straight / "policy.pt")
    print(f"  policy.pt, resumed vs uninterrupted: {cmp['tensors_equal']} of {cmp['tensors']} tensors equal "
          f"({cmp['elements']} values), keys equal {cmp['keys_equal']}, max |diff| {cmp['max_abs_diff']:g}")  # fmt: skip
    ck("bit-identical to the uninterrupted run (torch.equal, every tensor)",
       cmp["keys_equal"] and cmp["tensors_equal"] == cmp["tensors"] > 0, "")  # fmt: skip
    same_eval = (
        res2["eval"]["same"]["outcomes"]
        == json.loads((straight / "result.json").read_text())["eval"]["same"]["outcomes"]
    )
    ck("and evaluated to the same outcomes", same_eval, res2["eval"]["same"]["outcomes"])
    rec["resumed"] = {"job": m2.get("slurm_job_id"), "resumed_from_step": step, "global_step": m2["global_step"],
                      "uninterrupted_job": m3.get("slurm_job_id"), "weights": cmp}  # fmt: skip

    before = ((cell / "policy.pt").stat().st_mtime_ns, (cell / "result.json").read_text())
    rc4, log4 = r.run("resume_3", "resumed", *RESUME)
    subs = sorted((cell.parent / ".submitit").glob("*_submitted.pkl"), key=lambda f: f.stat().st_mtime)
    job4 = subs[-1].name.split("_submitted")[0]
    job_log = cell.parent / ".submitit" / f"{job4}_0_log.out"  # a cell's own lines go to its job's log
    said = job_log.read_text() if job_log.exists() else ""
    print(f"  the command once more: job {job4} ({job_log.name}): "
          + next((ln.strip() for ln in said.splitlines() if "done before" in ln), "(no skip line)"))  # fmt: skip
    after = ((cell / "policy.pt").stat().st_mtime_ns, (cell / "result.json").read_text())
    ck("a finished cell skips training", rc4 == 0 and "done before, skipped" in said and after == before,
       "policy.pt and result.json untouched")  # fmt: skip


def check_ddp(r: Runner, ck: Check, rec: dict[str, Any]) -> None:
    section("4. DDP under srun: 2 tasks (gloo, Lightning's SLURMEnvironment) against 1, same global batch")
    name = "experiment=act,seed=0,task=transfer_cube"
    t0 = time.perf_counter()
    two = r.sweep("ddp_2", "ddp2", *DDP, "trainer.devices=2", "trainer.strategy=ddp")
    one = r.sweep("ddp_1", "ddp1", *DDP)
    (rc2, log2), (rc1, log1) = r.finish(two), r.finish(one)
    rec["ddp_seconds"] = round(time.perf_counter() - t0, 1)
    if not ck("both sweeps exit 0", rc1 == 0 and rc2 == 0, f"exits {rc2} (2 tasks), {rc1} (1 task)"):
        print(tail(log2 if rc2 else log1))
        return
    runs = {n: r.work / f"ddp{n}" / "sweeps" / "table1_smoke" / name for n in (1, 2)}
    m = {n: json.loads((d / "metrics.json").read_text()) for n, d in runs.items()}
    acct = r.sacct([m[n]["slurm_job_id"] for n in (1, 2)])
    step_tasks = {n: {s: v["ntasks"] for s, v in acct.get(m[n]["slurm_job_id"], {}).get("steps", {}).items()}
                  for n in (1, 2)}  # fmt: skip
    for n in (2, 1):
        print(f"  {n} task{'s' if n > 1 else ''}: job {m[n]['slurm_job_id']} (steps: {step_tasks[n]}), "
              f"{m[n]['cluster_environment']}, world size {m[n]['world_size']}, step {m[n]['global_step']}, "
              f"val/l1 {m[n]['val/l1']:.4f}, train/loss {m[n]['train/loss']:.3f}, "
              f"{m[n]['samples_per_second']:.1f} samples/s")  # fmt: skip
    rel = abs(m[2]["val/l1"] - m[1]["val/l1"]) / m[1]["val/l1"]
    print(
        f"  val/l1: one process {m[1]['val/l1']:.4f}, two processes {m[2]['val/l1']:.4f} ({100 * rel:.2f} % apart)"
    )
    ck("srun started two tasks for the DDP job, one for the other", step_tasks[2].get("0") == "2"
       and step_tasks[1].get("0") == "1", step_tasks)  # fmt: skip
    ck("Lightning took SLURM's environment (SLURMEnvironment), world sizes 2 and 1",
       m[2]["cluster_environment"] == m[1]["cluster_environment"] == "SLURMEnvironment"
       and (m[2]["world_size"], m[1]["world_size"]) == (2, 1))  # fmt: skip
    ck("every rank ends with bit-identical weights", m[2].get("ddp_weights_in_sync") is True)
    ck("30 steps each", m[2]["global_step"] == m[1]["global_step"] == 30)
    ck("val/l1 within 5 % of the one-process run", rel <= 0.05, f"{100 * rel:.2f} %")
    ck("losses finite", all(abs(m[n]["train/loss"]) < 1e6 for n in (1, 2)))
    import torch

    blob = torch.load(runs[2] / "policy.pt", map_location="cpu", weights_only=True)
    res = json.loads((runs[2] / "result.json").read_text())
    ck("rank 0 alone wrote the run (one policy at step 30, no partial files) and evaluated it",
       blob["global_step"] == 30 and not list(runs[2].glob("*.partial*")) and res["status"] == "done")  # fmt: skip
    rec["ddp"] = {n: {k: m[n].get(k) for k in ("slurm_job_id", "cluster_environment", "world_size", "global_step",
                                                "val/l1", "train/loss", "samples_per_second", "ddp_weights_in_sync")}
                  for n in (1, 2)} | {"val_l1_rel_diff": rel}  # fmt: skip


# ------------------------------------------------------------------------------------- the cluster
def cluster(action: str, env: dict[str, str], check: bool = True) -> subprocess.CompletedProcess:
    p = subprocess.run([str(CLUSTER), action], env=env, capture_output=True, text=True, timeout=900)
    if check and p.returncode != 0:
        raise SystemExit(f"cluster.sh {action} failed (exit {p.returncode}):\n{p.stdout}{p.stderr}")
    return p


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--work", type=Path, default=ROOT / "outputs" / "slurm_check", help="scratch folder (emptied)"
    )
    ap.add_argument("--json", type=Path, default=None, help="write the figures here")
    ap.add_argument("--keep-up", action="store_true", help="leave the cluster running at the end")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    env = {**os.environ, "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl", "HYDRA_FULL_ERROR": "1"}
    env["SLURM_CONF"] = cluster("env", env).stdout.strip().split("=", 1)[1]
    was_up = cluster("status", env, check=False).returncode == 0
    run_dir = Path(env["SLURM_CONF"]).parent.parent / "run"  # the daemons' pid files (cluster.sh)
    ck, rec = Check(), {"host": os.uname().nodename}
    try:
        section("the cluster (experiments/slurm/cluster.sh up)")
        up = cluster("up", env)
        print(tail(up.stdout, 10))
        r = Runner(args.work.resolve(), env)
        sinfo = r.slurm("sinfo", "-N", "-o", "%N %P %c %m %T")
        node = r.slurm("scontrol", "show", "node").split()
        rec["sinfo"] = sinfo.strip()
        rec["node"] = {
            k: v
            for k, _, v in (w.partition("=") for w in node)
            if k in ("NodeName", "CPUTot", "RealMemory", "State")
        }
        print("  $ sinfo -N -o '%N %P %c %m %T'\n" + tail(sinfo, 5))
        rec["versions"] = {"slurm": r.slurm("sinfo", "--version").strip(),
                           "munge": subprocess.run(["munged", "--version"], capture_output=True, text=True).stdout.strip()}  # fmt: skip
        for d in ("table", "resumed", "uninterrupted", "ddp1", "ddp2", "logs"):
            shutil.rmtree(r.work / d, ignore_errors=True)
        r.logs.mkdir(parents=True, exist_ok=True)
        section("data: the smoke data set of transfer_cube (python -m vil.collect preset=smoke)")
        p = subprocess.run([sys.executable, "-m", "vil.collect", "preset=smoke", f"paths.root_dir={r.work / 'root'}"],
                           cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)  # fmt: skip
        print(tail(p.stdout, 1))
        if not ck("collected", p.returncode == 0, r.work / "root" / "data"):
            print(tail(p.stdout + p.stderr))
            return 1
        for step in (check_table, check_resume, check_failed, check_ddp):
            try:
                step(r, ck, rec)
            except Exception as e:  # one check's crash is its failure; the others still run
                ck(f"{step.__name__} ran", False, f"{type(e).__name__}: {e}")
        section("left behind on the cluster")
        q = r.slurm("squeue", "-h", "-o", "%i %T %j")
        ck("no job left in the queue", not q.strip(), q.strip() or "squeue empty")
    finally:
        if not was_up and not args.keep_up:
            pids = {f.stem: f.read_text().strip() for f in run_dir.glob("*.pid")}
            down = cluster("down", env, check=False)
            print("\n" + tail(down.stdout + down.stderr, 5))
            alive = [f"{n} ({pid})" for n, pid in pids.items() if Path(f"/proc/{pid}").exists()]
            steps = subprocess.run(
                ["pgrep", "-a", "-x", "slurmstepd"], capture_output=True, text=True
            ).stdout.strip()
            ck("slurm-down stopped the daemons slurm-up started, no job step left",
               down.returncode == 0 and not alive and not steps and not list(run_dir.glob("*.pid")),
               ", ".join([*alive, steps]) or f"{', '.join(sorted(pids))}: gone")  # fmt: skip
    wall = time.perf_counter() - t_start
    rec["checks"] = [{"name": n, "ok": ok, "detail": d} for n, ok, d in ck.results]
    rec["passed"], rec["wall_seconds"] = ck.passed, round(wall, 1)
    n_ok = sum(ok for _, ok, _ in ck.results)
    print(
        f"\nslurm-check: {'PASSED' if ck.passed else 'FAILED'} ({n_ok}/{len(ck.results)} checks) in {wall / 60:.1f} min"
    )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        # paths relative to the checkout: the record names no folder of the machine it ran on
        text = json.dumps(rec, indent=1, default=str).replace(f"{ROOT}/", "")
        atomic_write_text(args.json, text + "\n")
    return 0 if ck.passed else 1


if __name__ == "__main__":
    sys.exit(main())
