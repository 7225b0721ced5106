"""Scripted demonstrations: success over seeds, and the cross-check against gym-aloha's own task code."""

import numpy as np
import pytest

from vil.sim import AlohaEnv
from vil.sim.scripted import scripted_demo

SEEDS = range(10)


@pytest.fixture(scope="module")
def envs():
    out = {t: (AlohaEnv(t), AlohaEnv(t, control="ee")) for t in ("transfer_cube", "insertion")}
    yield out
    for j, e in out.values():
        j.close()
        e.close()


@pytest.fixture(scope="module")
def demos(envs):
    return {t: [scripted_demo(j, e, s) for s in SEEDS] for t, (j, e) in envs.items()}


@pytest.mark.parametrize("task, threshold", [("transfer_cube", 0.9), ("insertion", 0.9)])
def test_scripted_replay_success(demos, task, threshold):
    """Fraction of recorded joint-space replays reaching reward 4 (50-seed figure: `make bench`)."""
    rate = np.mean([d.success for d in demos[task]])
    assert rate >= threshold, f"{task}: {rate:.0%} of replays reach reward 4"


def test_weld_fix_is_what_makes_the_cube_script_work(envs):
    """Without the torque-scale fix MuJoCo 3 softens the weld and the script mostly fails (measured
    when porting ACT's sim to MuJoCo 3; the fix lives in vil/sim/assets.py)."""
    joint, _ = envs["transfer_cube"]
    soft = AlohaEnv("transfer_cube", control="ee", weld_torquescale=1.0)
    try:
        rate = np.mean([scripted_demo(joint, soft, s).success for s in SEEDS])
    finally:
        soft.close()
    assert rate <= 0.5


def test_act_insertion_values_fail_without_the_correction(envs):
    joint, ee = envs["insertion"]
    act = {"lift_right": 0.00715, "insert_x": 0.05}
    rate = np.mean([scripted_demo(joint, ee, s, script_kwargs=act).success for s in SEEDS])
    assert rate <= 0.6


def test_demo_layout(demos):
    d = demos["insertion"][0]
    assert d.qpos.shape == (400, 14) and d.action.shape == (400, 14) and d.env_state.shape == (400, 14)
    # actions are absolute joint targets + normalised gripper in [0, 1]
    assert d.action[:, [6, 13]].min() >= -1e-9 and d.action[:, [6, 13]].max() <= 1 + 1e-9
    # the replay tracks its actions: joints within 0.3 rad of the target one step later
    assert np.abs(d.qpos[1:, :6] - d.action[:-1, :6]).max() < 0.3


@pytest.mark.parametrize("task", ["transfer_cube", "insertion"])
def test_rewards_match_gym_aloha(demos, task):
    """Replaying recorded joint actions through gym-aloha's own task (dm_control physics, reward code)
    from the same object pose gives the same reward stage at every step. No rendering is involved."""
    from dm_control import mujoco as dm_mujoco
    from gym_aloha.tasks import sim as ga

    from vil.sim.assets import assets_dir
    from vil.sim.tasks import get_task

    task_cls = {"transfer_cube": ga.TransferCubeTask, "insertion": ga.InsertionTask}[task]
    physics = dm_mujoco.Physics.from_xml_path(str(assets_dir() / get_task(task).joint_xml))
    n_sub = int(round(0.02 / physics.model.opt.timestep))
    for d in demos[task][:3]:
        ref = task_cls()
        ga.BOX_POSE[0] = d.object_pose
        ref.initialize_episode(physics)
        rewards, qpos = [], []
        for a in d.action:
            qpos.append(ref.get_qpos(physics))
            ref.before_step(a, physics)
            physics.step(n_sub)
            ref.after_step(physics)
            rewards.append(ref.get_reward(physics))
        rewards = np.asarray(rewards)
        assert rewards.max() == d.max_reward
        # same stepping scheme and the same physical model: identical at every step, not just close
        np.testing.assert_array_equal(rewards, d.reward)
        np.testing.assert_allclose(np.asarray(qpos), d.qpos, rtol=0, atol=1e-12)
