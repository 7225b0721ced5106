"""The Gymnasium face of the simulator (`vil/TransferCube-v0`, `vil/Insertion-v0`): gymnasium's own
environment checker, seeded determinism, the camera a viewpoint option puts in place, and truncation."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import vil  # noqa: F401  (registers the environments)
from vil.sim.constants import START_ARM_POSE


@pytest.fixture
def cube():
    env = gym.make("vil/TransferCube-v0", height=24, width=32, max_episode_steps=3)
    yield env
    env.close()


def test_the_registered_env_passes_gymnasiums_checker(cube):
    from gymnasium.utils.env_checker import check_env

    check_env(cube.unwrapped, skip_render_check=False)  # raises on a broken space, seed or step contract
    assert set(gym.registry) >= {"vil/TransferCube-v0", "vil/Insertion-v0"}


def test_reset_seeds_the_scene_and_steps_truncate_at_the_limit(cube):
    obs0, info0 = cube.reset(seed=7)
    obs1, info1 = cube.reset(seed=7)
    _, info2 = cube.reset(seed=8)
    assert info0["seed"] == info1["seed"] == 7
    assert np.array_equal(info0["env_state"], info1["env_state"])  # the same cube pose
    assert not np.array_equal(info0["env_state"], info2["env_state"])  # another seed, another pose
    assert set(obs0["pixels"]) == {"wrist", "left"} and obs0["pixels"]["left"].shape == (24, 32, 3)
    assert np.array_equal(obs0["pixels"]["left"], obs1["pixels"]["left"])
    assert obs0["agent_pos"].shape == (14,) and cube.observation_space.contains(obs0)
    cube.reset(seed=7)
    hold = np.asarray(START_ARM_POSE[:14], float)
    flags = [cube.step(hold)[2:4] for _ in range(3)]
    assert flags == [(False, False), (False, False), (False, True)]  # not solved, truncated at step 3
    assert cube.render().shape == (24, 32, 3)


def test_a_viewpoint_option_replaces_the_exocentric_camera():
    same = gym.make("vil/Insertion-v0", height=24, width=32)
    novel = gym.make("vil/Insertion-v0", height=24, width=32, viewpoint="novel")
    try:
        a, b = same.reset(seed=0)[0]["pixels"], novel.reset(seed=0)[0]["pixels"]
        cams = ["wrist", "wrist2"]  # the two wrist cameras, then the exocentric one named by its option
        assert list(a) == [*cams, "left"] and list(b) == [*cams, "top"]
        assert np.array_equal(a["wrist"], b["wrist"])  # the same scene, seen from the same wrist
        assert (
            np.mean(np.abs(a["left"].astype(int) - b["top"].astype(int))) > 5
        )  # another camera, another picture
        assert novel.unwrapped.max_steps == same.unwrapped.max_steps > 0  # the task's evaluation length
    finally:
        same.close()
        novel.close()
