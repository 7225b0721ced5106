import numpy as np
import pytest

from vil.sim import AlohaEnv, get_task
from vil.sim.constants import START_ARM_POSE


@pytest.fixture(scope="module")
def cube_env():
    env = AlohaEnv("transfer_cube", height=48, width=64)
    yield env
    env.close()


def _rollout(env, seed, n=20):
    obs = env.reset(seed=seed)
    rng = np.random.default_rng(123)
    states = [obs["qpos"]]
    for _ in range(n):
        env.step(obs["qpos"] + rng.normal(0, 0.02, 14))
        states.append(env.observe()["qpos"])
    return np.array(states), env.render(["left", "wrist"])


def test_same_seed_same_state_and_pixels(cube_env):
    a = cube_env.reset(seed=7)
    im_a = cube_env.render(["left", "wrist"])
    b = cube_env.reset(seed=7)
    im_b = cube_env.render(["left", "wrist"])
    np.testing.assert_array_equal(a["env_state"], b["env_state"])
    for c in im_a:
        np.testing.assert_array_equal(im_a[c], im_b[c])
    s1, f1 = _rollout(cube_env, 7)
    s2, f2 = _rollout(cube_env, 7)
    np.testing.assert_array_equal(s1, s2)
    np.testing.assert_array_equal(f1["left"], f2["left"])


def test_different_seeds_differ(cube_env):
    a = cube_env.reset(seed=1)["env_state"]
    im_a = cube_env.render(["left"])["left"]
    b = cube_env.reset(seed=2)["env_state"]
    im_b = cube_env.render(["left"])["left"]
    assert np.linalg.norm(a[:3] - b[:3]) > 1e-3
    assert (im_a != im_b).any()


def test_initial_state_matches_reference(cube_env):
    obs = cube_env.reset(seed=0)
    np.testing.assert_allclose(cube_env.data.qpos[:16], START_ARM_POSE)
    x, y, z = obs["env_state"][:3]
    assert 0.0 <= x <= 0.2 and 0.4 <= y <= 0.6 and z == pytest.approx(0.05)
    np.testing.assert_allclose(obs["env_state"][3:7], [1, 0, 0, 0])
    assert obs["qpos"].shape == (14,) and obs["qvel"].shape == (14,)


def test_insertion_sampling_ranges():
    task = get_task("insertion")
    rng = np.random.default_rng(0)
    poses = np.array([task.sample_objects(rng) for _ in range(200)])
    assert poses[:, 0].min() >= 0.1 and poses[:, 0].max() <= 0.2  # peg x
    assert poses[:, 7].min() >= -0.2 and poses[:, 7].max() <= -0.1  # socket x
    assert poses[:, [1, 8]].min() >= 0.4 and poses[:, [1, 8]].max() <= 0.6


def test_control_timing(cube_env):
    """A control step is 10 physics steps of 2 ms (50 Hz), and a joint command is followed within
    that time scale: the arm covers most of a small commanded offset in 10 steps (0.2 s)."""
    cube_env.reset(seed=0)
    assert cube_env.model.opt.timestep == pytest.approx(0.002)
    t0 = cube_env.data.time
    q0 = cube_env.observe()["qpos"].copy()
    target = q0.copy()
    target[1] += 0.1  # the left shoulder, 0.1 rad
    for _ in range(10):
        cube_env.step(target)
    assert cube_env.data.time - t0 == pytest.approx(10 * 0.02)  # DT = 10 x 0.002 s
    moved = cube_env.observe()["qpos"][1] - q0[1]
    assert 0.05 < moved < 0.12, moved


def test_render_on_demand_only(cube_env, monkeypatch):
    calls = []
    r = cube_env._renderer(48, 64)
    monkeypatch.setattr(type(r), "render", lambda self: calls.append(1) or np.zeros((48, 64, 3), np.uint8))
    cube_env.reset(seed=0)
    for _ in range(5):
        cube_env.step(cube_env.observe()["qpos"])
    assert calls == []
    cube_env.render(["left"])
    assert len(calls) == 1


def test_bad_inputs_name_valid_choices(cube_env):
    with pytest.raises(ValueError, match="valid tasks: \\['insertion', 'transfer_cube'\\]"):
        get_task("pick_place")
    with pytest.raises(ValueError, match="unknown camera 'front'.*valid cameras"):
        cube_env.render(["front"])
    with pytest.raises(ValueError, match="shape \\(14,\\)"):
        cube_env.step(np.zeros(7))
    with pytest.raises(ValueError, match="valid: \\['ee', 'joint'\\]"):
        AlohaEnv("transfer_cube", control="torque")


def test_segmentation_classes(cube_env):
    from vil.sim import SEG_CLASSES

    cube_env.reset(seed=0)
    seg = cube_env.segment(["left"], 120, 160)["left"]
    present = set(np.unique(seg).tolist())
    assert {SEG_CLASSES[k] for k in ("background", "table", "arm", "gripper", "box")} <= present
    wrist = cube_env.segment(["wrist"], 120, 160)["wrist"]
    assert (wrist == SEG_CLASSES["gripper"]).mean() > 0.05  # the wrist camera sees its own gripper
