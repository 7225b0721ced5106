"""Sweeps through the real CLI: Table I's full smoke grid on joblib, submitit's local executor, failures and reruns."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from vil.table import TASKS, VIEWS, build_table, table_layout

REPO = Path(__file__).resolve().parents[1]


def _cli(*args: str, root: Path, timeout: int = 900, sweep: str = "table1") -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl", "HYDRA_FULL_ERROR": "1"}
    cmd = [sys.executable, "-m", "vil.sweep", "-m", f"+sweep={sweep}", "preset=smoke",
           f"paths.root_dir={root}", "trainer.progress=false", *args]  # fmt: skip
    p = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=timeout)
    if p.returncode != 0:  # the head of stderr holds what a crashed submitit controller printed
        err = p.stderr if len(p.stderr) < 8000 else p.stderr[:4000] + "\n[...]\n" + p.stderr[-4000:]
        pytest.fail(f"exit {p.returncode}\n--- stdout\n{p.stdout[-3000:]}\n--- stderr\n{err}")
    return p


@pytest.fixture(scope="session")
def sweep_root(smoke_data_root, tmp_path_factory) -> Path:
    """Smoke data of both tasks (the cube episodes are the session's; insertion recorded here)."""
    from tests.conftest import compose_config
    from vil.data.demos import run_collect

    root = tmp_path_factory.mktemp("sweeproot")
    shutil.copytree(smoke_data_root / "data", root / "data")
    run_collect(compose_config("collect", [f"paths.root_dir={root}", "preset=smoke", "task=insertion"]))
    yield root
    shutil.rmtree(root, ignore_errors=True)  # sweeps write every cell's run folder: free the disk


def _table(root: Path) -> dict:
    return json.loads((root / "outputs" / "sweeps" / "table1_smoke" / "table1.json").read_text())


@pytest.mark.slow  # the whole 14-cell grid: ~7 min on 2 cores (`make test-all`)
@pytest.mark.timeout(1800)
def test_full_smoke_sweep_on_joblib_fills_table_one(sweep_root):
    _cli("hydra/launcher=joblib", "hydra.launcher.n_jobs=2", "threads=1", root=sweep_root)
    sweep = sweep_root / "outputs" / "sweeps" / "table1_smoke"
    rows = _table(sweep_root)["rows"]
    assert len(rows) == len(table_layout("table1").rows) * len(TASKS) * len(VIEWS) == 42
    status = {(r["task"], r["method"], r["view"]): r["status"] for r in rows}
    for (task, m, v), s in status.items():
        want = "n/a" if m == "act_ego_only" and v != "same" else "ok"
        assert s == want, (task, m, v, s)
    ok = [r for r in rows if r["status"] == "ok"]
    assert all(r["trials"] == 2 and r["paper"] is not None for r in ok)
    # cells are named by their overrides alone, and every cell left its run and a video
    cell = sweep / "experiment=vil,seed=0,task=insertion"
    assert (cell / "policy.pt").exists() and (cell / "eval" / "novel" / "metrics.json").exists()
    assert list((cell / "eval" / "same" / "videos").glob("*.mp4"))
    for f in ("table1.md", "table1.csv", "table1.tex", "table1.png"):
        assert (sweep / f).stat().st_size > 200
    md = (sweep / "table1.md").read_text()
    assert "VIL res&swin" in md and "93.3" in md and "random-init" in md
    # the whole-sweep wall time (make bench) sums what every cell timed of itself
    from vil.table import cost_summary as summarise

    summary = summarise(sweep)
    assert summary["complete"] and summary["cells_done"] == summary["cells_expected"] == 14
    assert all(c["train_s"] > 0 and c["eval_s"] > 0 for c in summary["cells"])


def test_two_cells_on_submitit_local(sweep_root, tmp_path):
    out = tmp_path / "out"
    _cli("hydra/launcher=local", "experiment=act_ego_only", "task=transfer_cube", "seed=0,1",
         f"paths.output_dir={out}", "threads=1", root=sweep_root)  # fmt: skip
    cells = sorted((out / "sweeps" / "table1_smoke").glob("*/result.json"))
    assert [json.loads(c.read_text())["status"] for c in cells] == ["done", "done"]
    assert {c.parent.name for c in cells} == {
        "experiment=act_ego_only,seed=0,task=transfer_cube",
        "experiment=act_ego_only,seed=1,task=transfer_cube",
    }
    # conf/hydra/launcher/local.yaml: every job's files in one folder, named by job id (no per-job
    # folder for a job's controller to race its launcher to)
    jobs = out / "sweeps" / "table1_smoke" / ".submitit"
    logs = sorted(jobs.glob("*_0_log.out"))
    assert len(logs) == 2 and not [d for d in jobs.iterdir() if d.is_dir()]
    assert all((jobs / f"{f.name.split('_')[0]}_0_result.pkl").is_file() for f in logs)


def test_failed_cell_keeps_the_sweep_going_and_a_rerun_completes_only_it(sweep_root, tmp_path):
    root = tmp_path / "root"
    shutil.copytree(sweep_root / "data" / "transfer_cube", root / "data" / "transfer_cube")  # no insertion
    args = ("experiment=act_ego_only", "task=transfer_cube,insertion")
    _cli(*args, root=root)
    sweep = root / "outputs" / "sweeps" / "table1_smoke"
    cube, ins = (sweep / f"experiment=act_ego_only,seed=0,task={t}" / "result.json" for t in TASKS)
    assert json.loads(cube.read_text())["status"] == "done"
    failed = json.loads(ins.read_text())
    assert failed["status"] == "failed" and "insertion" in failed["error"]
    rows = {
        (r["task"], r["view"]): r["status"] for r in _table(root)["rows"] if r["method"] == "act_ego_only"
    }
    assert rows[("transfer_cube", "same")] == "ok" and rows[("insertion", "same")] == "failed"
    assert rows[("transfer_cube", "novel")] == "n/a"
    from vil.core.runtime import device_caps, resolve_precision

    assert f"precision: {resolve_precision('auto', device_caps('cpu'))[0]}." in _table(root)["caption"]
    cube_before = cube.read_text()
    shutil.copytree(sweep_root / "data" / "insertion", root / "data" / "insertion")
    p = _cli(*args, root=root)
    assert "done before, skipped" in p.stdout + p.stderr
    assert cube.read_text() == cube_before  # the finished cell was not redone
    again = json.loads(ins.read_text())
    assert again["status"] == "done" and again["attempts"] == 2
    # insertion is also evaluated for the authors' 700 steps (sweep.horizons), beside the table's figure
    long = json.loads((ins.parent / "eval" / "steps700" / "same" / "metrics.json").read_text())
    assert long["protocol"]["max_steps"] == 700 and again["eval_at"]["700"]["same"]["n"] == long["n"] == 2
    assert (
        json.loads((ins.parent / "eval" / "same" / "metrics.json").read_text())["protocol"]["max_steps"]
        != 700
    )
    assert "eval_at" not in json.loads(cube.read_text())  # the cube has no extra horizon
    # a done cell that lacks a horizon gets it without training again
    weights = (ins.parent / "policy.pt").stat().st_mtime_ns
    shutil.rmtree(ins.parent / "eval" / "steps700")
    ins.write_text(json.dumps({k: v for k, v in again.items() if k != "eval_at"}))
    p = _cli("experiment=act_ego_only", "task=insertion", root=root)
    assert "done before, skipped" in p.stdout + p.stderr
    third = json.loads(ins.read_text())
    assert third["eval_at"]["700"]["same"]["outcomes"] == again["eval_at"]["700"]["same"]["outcomes"]
    assert (ins.parent / "policy.pt").stat().st_mtime_ns == weights and third["attempts"] == 2
    table = build_table(sweep)  # the table is a pure function of the folder
    assert {r["status"] for r in table["rows"] if r["method"] == "act_ego_only" and r["view"] == "same"} == {
        "ok"
    }


@pytest.mark.slow  # ~1 min (`make test-all`); the short multiruns above keep the CLI in `make test`
def test_robustness_sweep_labels_mechanisms_and_reports_verdicts(sweep_root, tmp_path):
    """conf/sweep/robustness.yaml through the CLI: each mechanism overlay is its own cell and table
    row (`act+plucker`), a mechanism that cannot start fails with the command that fixes it, and the
    report answers the hypotheses it has data for."""
    from experiments.robustness.report import report

    out = tmp_path / "out"
    _cli("mechanism=none,plucker,pretrain,pretrain_appearance", "seed=0", f"paths.output_dir={out}", sweep="robustness",
         root=sweep_root)  # fmt: skip
    sweep = out / "sweeps" / "robustness_smoke"
    res = {c.parent.name: json.loads(c.read_text()) for c in sweep.glob("*/result.json")}
    assert set(res) == {
        f"experiment=act,mechanism={m},seed=0,task=transfer_cube"
        for m in ("none", "plucker", "pretrain", "pretrain_appearance")
    }
    plucker = res["experiment=act,mechanism=plucker,seed=0,task=transfer_cube"]
    assert (
        plucker["status"] == "done"
        and plucker["method"] == "act+plucker"
        and plucker["mechanism"] == "plucker"
    )
    failed = res["experiment=act,mechanism=pretrain,seed=0,task=transfer_cube"]
    assert failed["status"] == "failed" and "python -m vil.pretrain mechanism=pretrain`" in failed["error"]
    failed = res["experiment=act,mechanism=pretrain_appearance,seed=0,task=transfer_cube"]
    assert failed["status"] == "failed" and "mechanism=pretrain_appearance" in failed["error"]
    # the sweep's callback wrote the robustness layout; the report adds the verdicts
    rows = {(r["method"], r["view"]): r for r in json.loads((sweep / "robustness.json").read_text())["rows"]}
    assert rows[("act+plucker", "novel")]["status"] == "ok" and rows[("act+plucker", "novel")]["trials"] == 2
    assert rows[("act+pretrain", "same")]["status"] == "failed"
    assert (
        rows[("act+augment", "same")]["status"] == "missing" and rows[("vil", "same")]["status"] == "missing"
    )
    rep = report([sweep], tmp_path / "report")
    v = {x["hypothesis"]: x for x in rep["verdicts"]}

    # R4's verdict is the pre-registered rule applied to the rows (plucker's gain over act on each
    # shifted view: refuted at >= +12 of 60, supported at <= +6 of 60), recomputed here from the table
    def rate(m, view):
        r = rows[(m, view)]
        return round(r["successes"] / r["trials"], 9)

    top = max(round(rate("act+plucker", s) - rate("act", s), 9) for s in ("symmetric", "novel"))
    want = "refuted" if top >= 0.2 else ("supported" if top <= 0.1 else "neither")
    assert v["R4"]["verdict"] == want and v["R4"]["provisional"]
    assert v["R6"]["verdict"] == "not measured"
    assert "act+plucker" in (tmp_path / "report" / "robustness.md").read_text()
    assert (tmp_path / "report" / "robustness.png").stat().st_size > 1000


def test_cell_names_hold_swept_keys_only_and_a_changed_budget_is_retrained(sweep_root, tmp_path):
    """Constant overrides stay out of cell names; a cell whose training config changed is retrained
    (the old one set aside under _superseded/), and the table never averages the two recipes."""
    out = tmp_path / "out"
    base = ("experiment=act_ego_only", "task=transfer_cube", f"paths.output_dir={out}", "threads=1")
    _cli(*base, "trainer.max_steps=4", "seed=0,1", f"paths.data_dir={sweep_root / 'data'}", root=sweep_root)
    sweep = out / "sweeps" / "table1_smoke"
    names = sorted(p.name for p in sweep.iterdir() if p.is_dir())
    assert names == [f"experiment=act_ego_only,seed={s},task=transfer_cube" for s in (0, 1)]
    cell = sweep / names[0]
    first = json.loads((cell / "result.json").read_text())
    assert first["max_steps"] == 4 and first["config_fingerprint"] and first["recipe"]
    assert first["provenance"]["git"] is None or len(first["provenance"]["git"]["commit"]) == 40
    seed1 = json.loads((sweep / names[1] / "result.json").read_text())
    assert seed1["recipe"] == first["recipe"] and seed1["config_fingerprint"] != first["config_fingerprint"]

    p = _cli(*base, "trainer.max_steps=6", "seed=0", root=sweep_root)
    assert "done before" not in p.stdout
    console = (p.stdout + p.stderr).strip().splitlines()  # quiet: Hydra's launch lines, one per cell, table
    assert "GPU available" not in p.stdout + p.stderr and len(console) <= 5, console
    assert any(ln.startswith("[job 1/1] cell experiment=act_ego_only,seed=0") for ln in console), console
    again = json.loads((cell / "result.json").read_text())
    assert again["max_steps"] == 6 and again["attempts"] == 1 and again["recipe"] != first["recipe"]
    (old,) = (sweep / "_superseded").glob(f"{names[0]}@*/result.json")
    assert json.loads(old.read_text()) == first  # kept as it was, with its run
    assert (old.parent / "policy.pt").exists()
    t = build_table(sweep)
    row = next(
        r
        for r in t["rows"]
        if (r["method"], r["task"], r["view"]) == ("act_ego_only", "transfer_cube", "same")
    )
    assert row["seeds"] == [0]  # seed 1 (4 steps) is another recipe than seed 0's 6 steps
    assert "Not mixed in" in t["caption"] and "act_ego_only transfer_cube seed 1 (4 steps)" in t["caption"]


@pytest.mark.slow  # ~1 min (`make test-all`)
def test_killed_sweep_parent_takes_its_joblib_workers(sweep_root, tmp_path):
    """SIGKILL to a joblib sweep's launching process: its loky workers end within seconds instead of
    training on unattended (they outlived the parent before vil.core.runtime.watch_parent)."""
    import signal
    import time

    import psutil

    env = {**os.environ, "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl"}
    cmd = [sys.executable, "-m", "vil.sweep", "-m", "+sweep=table1", "preset=smoke", f"paths.root_dir={sweep_root}",
           f"paths.output_dir={tmp_path}", "experiment=act_ego_only", "task=transfer_cube", "seed=0,1",
           "trainer.max_steps=2000", "threads=1", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2"]  # fmt: skip
    p = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    tree = psutil.Process(p.pid)
    workers: list = []
    try:
        deadline = time.time() + 240
        cells = tmp_path / "sweeps" / "table1_smoke"
        while len(list(cells.glob("*/checkpoints"))) < 2:  # both cells are training
            assert p.poll() is None and time.time() < deadline
            time.sleep(0.5)
        workers = [c for c in tree.children() if "LokyProcess" in " ".join(c.cmdline())]
        assert len(workers) == 2
        os.kill(p.pid, signal.SIGKILL)
        p.wait()
        gone, alive = psutil.wait_procs(workers, timeout=15)
        assert not alive, f"{len(alive)} loky workers outlived the killed sweep"
    finally:  # never leave a training sweep behind, whatever failed
        for c in [*workers, *(tree.children(recursive=True) if tree.is_running() else []), tree]:
            try:
                c.kill()
            except psutil.NoSuchProcess:
                pass


def test_job_progress_is_empty_outside_a_multirun_job_and_counts_inside_one(monkeypatch):
    """A Hydra config whose job number is unset (composed outside a launcher, or one a test left behind) gives no
    `[job n/N]` prefix rather than an error in the middle of recording a cell."""
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import OmegaConf

    from tests.conftest import compose_config
    from vil.core.config import JOBS_ENV, job_progress

    cfg = compose_config("train", ["preset=smoke"], return_hydra_config=True)
    monkeypatch.setenv(JOBS_ENV, "24")
    try:
        HydraConfig.instance().set_config(cfg)
        assert OmegaConf.is_missing(cfg.hydra.job, "num") and job_progress() == ""
        OmegaConf.set_readonly(cfg.hydra, False)
        cfg.hydra.job.num = 2
        HydraConfig.instance().set_config(cfg)
        assert job_progress() == "[job 3/24] "
    finally:
        HydraConfig.instance().cfg = None
