"""What a table shows: the grid (Table I's tasks and viewpoints), the paper's Table I numbers, and the
layouts (which methods are rows, on which tasks, into which files under which title)."""

from __future__ import annotations

from typing import Any

from vil.config import sweep_columns

TASKS = ("transfer_cube", "insertion")
VIEWS = ("same", "symmetric", "novel")
# The paper's Table I (success %, 3 seeds x 20 trials), by method. Missing: n/a in the paper (ego-only
# has no exocentric camera to move).
_PAPER_COLUMNS = ("act", "dp", "act_res18_res50", "act_res_vit", "act_all_swin", "vil", "act_ego_only")
PAPER: dict[tuple[str, str], dict[str, float]] = {
    key: {m: v for m, v in zip(_PAPER_COLUMNS, row, strict=True) if v is not None}
    for key, row in {
        ("transfer_cube", "same"): [93.3, 76.7, 91.7, 90.0, 88.3, 91.7, 83.3],
        ("transfer_cube", "symmetric"): [21.7, 11.7, 33.3, 71.7, 70.0, 83.3, None],
        ("transfer_cube", "novel"): [3.3, 18.3, 23.3, 1.7, 76.7, 93.3, None],
        ("insertion", "same"): [50.0, 43.3, 36.7, 33.3, 43.3, 56.7, 46.7],
        ("insertion", "symmetric"): [13.3, 8.3, 28.3, 6.7, 35.0, 51.7, None],
        ("insertion", "novel"): [1.7, 13.3, 20.0, 5.0, 33.3, 53.3, None],
    }.items()
}


def paper_value(task: str, method: str, view: str) -> float | None:
    return PAPER.get((task, view), {}).get(method)


# Robustness layout (experiments/robustness/): baselines first, then each mechanism on `act`, in
# the order of the pre-registration; arm removal, view_stable_objects and hires (added post hoc) last.
MECHANISMS = ("augment", "plucker", "view_stable", "pretrain", "pretrain_wide", "pretrain_appearance",
              "pretrain_wide_appearance", "multiview", "arm_removal", "view_stable_objects", "hires")  # fmt: skip
ROBUSTNESS: dict[str, str] = {
    "act": "ACT (random init)",
    "vil": "VIL res&swin (random init)",
    **{f"act+{m}": f"ACT + {m}" for m in MECHANISMS},
}
# The pretrained-trunk study (experiments/pretrained/): the core pair beside the random-init baselines
PRETRAINED: dict[str, str] = {
    "act": "ACT (ResNet18, random init)",
    "vil": "VIL res&swin (random init)",
    "vil_effnet_random": "VIL res&effnet-lite0 (exo random init, frozen)",
    "vil_effnet_imagenet": "VIL res&effnet-lite0 (exo ImageNet, frozen)",
}
LAYOUTS: dict[str, dict[str, Any]] = {
    "table1": {"methods": None, "tasks": TASKS, "stem": "table1", "title": "Table I (reproduction)"},
    "pretrained": {
        "methods": PRETRAINED,
        "tasks": None,
        "stem": "pretrained",
        "title": "Frozen ImageNet features on the exocentric camera (experiments/pretrained/)",
    },
    "robustness": {
        "methods": ROBUSTNESS,
        "tasks": None,  # the tasks the folders hold (the cube; insertion for the best mechanism)
        "stem": "robustness",
        "title": "Viewpoint robustness without ImageNet weights (experiments/robustness/)",
    },
}


def table1_methods() -> dict[str, str]:
    """Table I's columns: the experiments `conf/sweep/table1.yaml` sweeps -> their `sweep.labels`."""
    return sweep_columns("table1")


def table1_comparisons() -> list[tuple[str, str]]:
    """The pre-registered comparisons (experiments/table1/README.md): each method against `act`, and
    `vil` against `act_all_swin`."""
    methods = table1_methods()
    return [(m, "act") for m in methods if m != "act"] + [("vil", "act_all_swin")]
