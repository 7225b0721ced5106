"""Gymnasium environments `vil/TransferCube-v0` and `vil/Insertion-v0` over `AlohaEnv`.
`gymnasium.make("vil/TransferCube-v0", cameras=["wrist", "left"], viewpoint="symmetric")`: `viewpoint`
is a viewpoint option name (conf/viewpoint/) or a viewpoint config dict, whose camera replaces the
task's training view. Observations are {"agent_pos": (14,), "pixels": {cam: (H, W, 3)}}, only the listed
cameras rendered, once per step; an episode is `terminated` when the reward reaches 4. Example:
docs/architecture.md (The simulation without Hydra)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .env import AlohaEnv
from .tasks import get_task
from .viewpoints import load_viewpoint, path_from_config


class AlohaGymEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        task: str = "transfer_cube",
        cameras: list[str] | None = None,
        viewpoint: str | dict = "same",
        height: int = 96,
        width: int = 128,
        max_episode_steps: int | None = None,
        render_mode: str = "rgb_array",
        **env_kwargs: Any,
    ):
        t = get_task(task)
        vp = load_viewpoint(viewpoint)
        self.exocentric = vp["name"]
        self.sim = AlohaEnv(
            t, viewpoints={vp["name"]: path_from_config(vp)}, height=height, width=width, **env_kwargs
        )
        self.cameras = list(cameras) if cameras is not None else [*t.egocentric, self.exocentric]
        self.render_mode = render_mode
        self.max_steps = max_episode_steps or t.eval_len
        img = {c: spaces.Box(0, 255, (height, width, 3), np.uint8) for c in self.cameras}
        self.observation_space = spaces.Dict(
            {"agent_pos": spaces.Box(-np.inf, np.inf, (14,), np.float64), "pixels": spaces.Dict(img)}
        )
        self.action_space = spaces.Box(-np.inf, np.inf, (14,), np.float64)
        self._steps = 0

    def _obs(self) -> dict:
        return {"agent_pos": self.sim.observe()["qpos"], "pixels": self.sim.render(self.cameras)}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is None:
            seed = int(self.np_random.integers(2**31))
        self.sim.reset(seed=seed)
        self._steps = 0
        return self._obs(), {"seed": seed, "env_state": self.sim.observe()["env_state"]}

    def step(self, action):
        r = self.sim.step(np.asarray(action, float))
        self._steps += 1
        success = r >= self.sim.task.max_reward
        return self._obs(), float(r), bool(success), self._steps >= self.max_steps, {"is_success": success}

    def render(self):
        return self.sim.render([self.exocentric])[self.exocentric]

    def close(self):
        self.sim.close()


def register_envs() -> None:
    for env_id, task in (("vil/TransferCube-v0", "transfer_cube"), ("vil/Insertion-v0", "insertion")):
        if env_id not in gym.registry:
            gym.register(env_id, entry_point="vil.sim.gym_env:AlohaGymEnv", kwargs={"task": task})
