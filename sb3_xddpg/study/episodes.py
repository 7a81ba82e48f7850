"""The explorers' open episodes, kept in a checkpoint as what replays them (:func:`continue_episodes`)."""

import copy
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from sb3_xddpg.common.notices import warn


@dataclass
class EpisodeRecord:
    """
    What replays one env's open episode.

    :param rng_state: The env's ``np_random`` bit generator state right before the episode's ``reset``
    :param seed: The ``seed`` that ``reset`` was given (None: the generator went on)
    :param options: The ``options`` that ``reset`` was given
    :param actions: The actions of the episode so far, in order
    """

    rng_state: dict[str, Any]
    seed: int | None = None
    options: dict[str, Any] | None = None
    actions: list[np.ndarray] = field(default_factory=list)


class EpisodeRecorder(gym.Wrapper):
    """
    Records the open episode of the env it wraps (:class:`EpisodeRecord`) and replays one; the env is left as it is.

    :param env: The env, outermost wrapper included (SB3's ``Monitor``), whose state a replay rebuilds
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self._record: EpisodeRecord | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        state = dict(copy.deepcopy(self.env.unwrapped.np_random.bit_generator.state))
        self._record = EpisodeRecord(rng_state=state, seed=seed, options=copy.deepcopy(options))
        return self.env.reset(seed=seed, options=options)

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        if self._record is not None:
            self._record.actions.append(np.array(action, copy=True))
        return self.env.step(action)

    def episode_record(self) -> EpisodeRecord | None:
        """:return: A copy of the open episode's record, None before the first ``reset``"""
        return copy.deepcopy(self._record)

    def replay_episode(self, record: EpisodeRecord) -> Any:
        """
        Reset the env as ``record``'s episode was and take its actions.

        :param record: What :meth:`episode_record` returned
        :return: The observation after the last action (the reset's, if there is none)
        :raises ValueError: if the episode ends before its last action (a non-deterministic env, or another env)
        """
        self.env.unwrapped.np_random.bit_generator.state = copy.deepcopy(record.rng_state)
        observation, _ = self.env.reset(seed=record.seed, options=copy.deepcopy(record.options))
        for step, action in enumerate(record.actions):
            observation, _, terminated, truncated, _ = self.env.step(action)
            if (terminated or truncated) and step < len(record.actions) - 1:
                raise ValueError(f"the replayed episode ended at action {step + 1} of {len(record.actions)}")
        self._record = copy.deepcopy(record)
        return observation


def record_episodes(env: VecEnv) -> list[EpisodeRecord] | None:
    """
    :param env: A model's training env
    :return: Each env's open episode record; None unless each is wrapped in an :class:`EpisodeRecorder` and has begun
        one, and ``env`` has no VecEnv wrapper (whose state, VecNormalize's statistics say, a replay does not rebuild)
    """
    if isinstance(env, VecEnvWrapper) or not all(env.env_is_wrapped(EpisodeRecorder)):
        return None
    records = env.env_method("episode_record")
    return None if any(r is None for r in records) else records


def continue_episodes(model: BaseAlgorithm, records: list[EpisodeRecord]) -> bool:
    """
    Replay ``records`` into a model loaded with ``force_reset=False``, so that it continues the saved episodes.

    :param model: The loaded model, its envs wrapped in :class:`EpisodeRecorder`, its ``_last_obs`` the saved one
    :param records: The saved model's :func:`record_episodes`
    :return: Whether the episodes continue
    :raises ValueError: if ``records`` is not one record per env, or the env is not made as ``model`` needs
    """
    env = model.get_env()
    assert env is not None
    if isinstance(env, VecEnvWrapper) or len(records) != env.num_envs or not all(env.env_is_wrapped(EpisodeRecorder)):
        raise ValueError(
            f"records holds {len(records)} episodes for {env.num_envs} envs (each wrapped in an EpisodeRecorder, in a "
            "VecEnv without VecEnv wrappers)"
        )
    saved = model._last_obs
    replayed = None
    try:
        replayed = np.stack([env.env_method("replay_episode", r, indices=[i])[0] for i, r in enumerate(records)])
    except ValueError as error:
        reason = str(error)
    else:
        reason = "the replay reached other observations than the model was saved with"
    if replayed is not None and isinstance(saved, np.ndarray) and saved.shape == replayed.shape:
        if np.array_equal(replayed.astype(saved.dtype), saved):
            # The episodes go on: the seeds the new VecEnv was made with are for new ones, which it never begins.
            env._reset_seeds()
            env._reset_options()
            return True
    warn(f"the explorers' episodes could not be replayed ({reason}): the resumed run begins new episodes")
    model._last_obs = None
    return False
