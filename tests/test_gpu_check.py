"""`make gpu-check DRY_RUN=1`: the GPU check's own script, on the CPU at smoke size, so that a broken
script cannot hide until a GPU machine is lent."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_gpu_check_dry_run_through_make(smoke_data_root, tmp_path):
    work, out = tmp_path / "work", tmp_path / "gpu.json"
    shutil.copytree(smoke_data_root / "data", work / "data")  # the session's smoke episodes: no re-collection
    env = {k: v for k, v in os.environ.items() if not k.startswith("MAKE")}
    p = subprocess.run(
        ["make", "--no-print-directory", "gpu-check", "DRY_RUN=1", f"GPU_CHECK_ARGS=--work {work} --out {out}"],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert p.returncode == 0, p.stdout[-4000:] + p.stderr[-2000:]
    res = json.loads(out.read_text())
    assert res["ok"] and res["mode"].startswith("dry-run")
    assert set(res["steps"]) == {"device", "collect", "train_vil", "train_act", "eval"}
    from vil.core.runtime import device_caps, resolve_precision

    want = resolve_precision("auto", device_caps("cpu"))[0]
    for exp, steps in (("vil", res["sizes"]["vil_steps"]), ("act", res["sizes"]["act_steps"])):
        t = res["train"][exp]
        assert t["status"] == "done" and t["global_step"] == steps and t["samples_per_second"] > 0
        assert t["precision"] == want
    assert res["train"]["act"]["n_trainable"] > res["train"]["vil"]["n_trainable"]  # act trains its trunk
    ev = res["eval"]
    assert ev["episodes"] == 2 and ev["steps"] == 2 * res["sizes"]["eval_steps"] and ev["control_hz"] > 0
    assert res["device"]["device"]["kind"] == "cpu" and res["device"]["auto_precision"] == want
