"""A small env whose episodes last longer the better the policy: each step asks for the action that matches the
observation, pays ``1 - |error|`` and ends the episode at an error above ``tolerance``, or at ``max_steps``."""

from typing import ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class GrowingEpisodes(gym.Env):
    """
    Observation ``s`` uniform in [-1, 1], the right action ``cos(pi * s)``: an untrained actor (a near-linear map)
    fails in a step or two, a policy that has learned it plays ``max_steps`` steps worth about 1 each. The episode
    length, and the price of a held-out episode with it, grow with the policy's quality, as on the locomotion envs whose
    episodes end when the body falls.

    :param max_steps: The episode's step limit (its truncation; registered as its ``TimeLimit`` too)
    :param tolerance: The action error that ends the episode
    :param render_mode: Gymnasium's (the env draws nothing)
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"]}
    observation_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self, max_steps: int = 100, tolerance: float = 0.5, render_mode: str | None = None) -> None:
        self.max_steps, self.tolerance, self.render_mode = max_steps, tolerance, render_mode
        self._steps = 0
        self._obs = np.zeros(1, np.float32)

    def _observe(self) -> np.ndarray:
        self._obs = self.np_random.uniform(-1.0, 1.0, size=1).astype(np.float32)
        return self._obs.copy()

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._steps = 0
        return self._observe(), {}

    def step(self, action):
        error = float(abs(np.clip(action[0], -1.0, 1.0) - np.cos(np.pi * self._obs[0])))
        self._steps += 1
        terminated = error > self.tolerance
        truncated = not terminated and self._steps >= self.max_steps
        return self._observe(), 1.0 - error, terminated, truncated, {}


ENV_ID = "GrowingEpisodes-v0"
if ENV_ID not in gym.registry:
    gym.register(ENV_ID, entry_point=GrowingEpisodes, max_episode_steps=100)
