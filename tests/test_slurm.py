"""SLURM: the sbatch scripts hydra/launcher=slurm and slurm_cpu make (no cluster needed), and a sweep
submitted to a real one-node cluster of this host (experiments/slurm/cluster.sh; `slow`: `make
test-all`, root and Debian's packages). `make slurm-check` (experiments/slurm/check.py) is the whole
check: cancel and resume, a failed cell, DDP under srun."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import compose_config

REPO = Path(__file__).resolve().parents[1]
CLUSTER = REPO / "experiments" / "slurm" / "cluster.sh"


def sbatch_script(tmp_path: Path, monkeypatch, *overrides: str) -> str:
    """The sbatch file hydra-submitit-launcher would submit for a Table I cell with these overrides:
    the launcher config resolved as in a sweep, passed to submitit as the plugin's `launch` does."""
    import submitit
    from hydra.core.hydra_config import HydraConfig
    from hydra_plugins.hydra_submitit_launcher.config import BaseQueueConf
    from omegaconf import OmegaConf
    from submitit.slurm.slurm import SlurmExecutor

    cfg = compose_config("train", ["+sweep=table1", "preset=smoke", f"paths.root_dir={tmp_path}", *overrides],
                         return_hydra_config=True)  # fmt: skip
    try:
        HydraConfig.instance().set_config(cfg)
        params = OmegaConf.to_container(cfg.hydra.launcher, resolve=True)
    finally:
        HydraConfig.instance().cfg = None
    params.pop("_target_")
    monkeypatch.setattr(SlurmExecutor, "affinity", classmethod(lambda cls: 2))  # `srun` need not exist here
    ex = submitit.AutoExecutor(cluster="slurm", folder=params.pop("submitit_folder"),
                               slurm_max_num_timeout=params.pop("max_num_timeout"))  # fmt: skip
    base = set(OmegaConf.structured(BaseQueueConf).keys())
    ex.update_parameters(**{k if k in base else f"slurm_{k}": v for k, v in params.items()})
    return ex._executor._make_submission_file_text("python -m submitit.core._submit x", "uid")


def _flags(script: str) -> dict[str, str]:
    return dict(
        ln[len("#SBATCH --") :].partition("=")[::2] for ln in script.splitlines() if ln.startswith("#SBATCH")
    )


def test_cpu_launcher_asks_for_no_gpu_and_the_cores_the_job_uses(tmp_path, monkeypatch):
    f = _flags(sbatch_script(tmp_path, monkeypatch, "hydra/launcher=slurm_cpu", "threads=3"))
    assert not any("gpu" in k or "gres" in k for k in f) and "partition" not in f, f  # the default partition
    assert (
        f["cpus-per-task"] == "3" and f["mem"] == "4GB" and f["ntasks-per-node"] == "1" and f["nodes"] == "1"
    )
    assert f["time"] == "1440"
    # every job's files in one folder, named by job id: no per-job folder that a starting job could
    # need before the launcher has made it (SLURM fails a job whose log folder is missing)
    sweep = tmp_path / "outputs" / "sweeps" / "table1_smoke"
    assert f["output"] == f"{sweep}/.submitit/%j_0_log.out"
    # DDP on CPUs: one task per process, each with its threads' cores
    f = _flags(sbatch_script(tmp_path, monkeypatch, "hydra/launcher=slurm_cpu", "threads=1", "trainer.devices=2",
                             "trainer.strategy=ddp", "trainer.accelerator=cpu"))  # fmt: skip
    assert f["ntasks-per-node"] == "2" and f["cpus-per-task"] == "1" and not any("gpu" in k for k in f)


def test_gpu_launcher_asks_for_a_gpu_per_process(tmp_path, monkeypatch):
    f = _flags(sbatch_script(tmp_path, monkeypatch, "hydra/launcher=slurm", "preset=paper", "trainer.devices=4",
                             "trainer.strategy=ddp"))  # fmt: skip
    assert f["partition"] == "gpu" and f["gpus-per-node"] == "4" and f["ntasks-per-node"] == "4"
    assert f["cpus-per-task"] == "8" and f["mem"] == "12GB" and f["time"] == "720"
    assert f["output"].endswith("/.submitit/%j_0_log.out")


# ------------------------------------------------------------------------------- a real cluster
def _can_run_a_cluster() -> str | None:
    if os.geteuid() != 0:
        return "the one-node cluster runs its daemons as root"
    if not shutil.which("apt-get") or not shutil.which("dpkg-query"):
        return "experiments/slurm/cluster.sh installs Debian's packages"
    return None


@pytest.fixture(scope="module")
def slurm_cluster():
    """A one-node SLURM cluster of this host for this module, in its own folder and ports (a cluster of
    `make slurm-up` may run beside it); stopped afterwards, its daemons checked gone."""
    if why := _can_run_a_cluster():
        pytest.skip(why)
    # under the repository's scratch folder, not pytest's: munged wants every folder above its socket
    # searchable by all, and pytest's are private
    state = REPO / "outputs" / "slurm_test"
    shutil.rmtree(state, ignore_errors=True)
    env = {**os.environ, "SLURM_DIR": str(state), "SLURM_PORT_BASE": "17817"}
    up = subprocess.run([str(CLUSTER), "up"], env=env, capture_output=True, text=True, timeout=900)
    assert up.returncode == 0, up.stdout + up.stderr
    env["SLURM_CONF"] = str(state / "etc" / "slurm.conf")
    pids = {f.stem: f.read_text().strip() for f in (state / "run").glob("*.pid")}
    assert set(pids) == {"munged", "mariadbd", "slurmdbd", "slurmctld", "slurmd"}
    try:
        yield env
    finally:
        down = subprocess.run([str(CLUSTER), "down"], env=env, capture_output=True, text=True, timeout=300)
        assert down.returncode == 0, down.stdout + down.stderr
        assert not [n for n, pid in pids.items() if Path(f"/proc/{pid}").exists()], pids
        assert not list((state / "run").glob("*.pid"))
        shutil.rmtree(state, ignore_errors=True)


@pytest.mark.slow  # the cluster's start (packages when missing) and two SLURM jobs: ~1-2 min
@pytest.mark.timeout(1800)
def test_two_cells_as_slurm_jobs(slurm_cluster, smoke_data_root, tmp_path):
    env = {**slurm_cluster, "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl", "HYDRA_FULL_ERROR": "1"}
    sinfo = subprocess.run(
        ["sinfo", "-h", "-o", "%T %c"], env=env, capture_output=True, text=True
    ).stdout.split()
    assert sinfo[0] == "idle" and int(sinfo[1]) == os.cpu_count()  # the node is this host (`slurmd -C`)
    cmd = [sys.executable, "-m", "vil.sweep", "-m", "+sweep=table1", "preset=smoke", "hydra/launcher=slurm_cpu",
           "threads=1", "experiment=act_ego_only", "task=transfer_cube", "seed=0,1", f"paths.root_dir={smoke_data_root}",
           f"paths.output_dir={tmp_path}", "trainer.progress=false"]  # fmt: skip
    p = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=1200)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    sweep = tmp_path / "sweeps" / "table1_smoke"
    cells = [json.loads(f.read_text()) for f in sorted(sweep.glob("*/result.json"))]
    assert [c["status"] for c in cells] == ["done", "done"]
    jobs = [c["slurm_job_id"] for c in cells]
    assert len(set(jobs)) == 2 and all(j and "_" in j for j in jobs)  # two tasks of one job array
    acct = subprocess.run(["sacct", "-n", "-P", "-X", "-o", "JobID,State", *[a for j in jobs for a in ("-j", j)]],
                          env=env, capture_output=True, text=True).stdout  # fmt: skip
    assert dict(ln.split("|") for ln in acct.split()) == {j: "COMPLETED" for j in jobs}
    m = json.loads((sweep / "experiment=act_ego_only,seed=1,task=transfer_cube" / "metrics.json").read_text())
    assert m["cluster_environment"] == "SLURMEnvironment" and m["slurm_job_id"] == jobs[1]
    assert (sweep / "table1.json").exists()
