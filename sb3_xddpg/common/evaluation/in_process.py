"""The evaluator that runs the population's episodes in the learner's own process."""

import time

import gymnasium as gym
import numpy as np
from stable_baselines3.td3.policies import Actor

from sb3_xddpg.common.evaluation.envs import EnvFactory
from sb3_xddpg.common.evaluation.rollout import rollout_population
from sb3_xddpg.common.evaluation.types import (
    EvaluationRequest,
    PendingEvaluation,
    PopulationEvaluator,
    PopulationRollout,
    Transitions,
)
from sb3_xddpg.common.observations import Observations, map_observations
from sb3_xddpg.common.population import StackedActor


def wave_width(population_size: int, n_episodes: int, max_envs: int) -> int:
    """
    :param population_size: Number of individuals
    :param n_episodes: Episodes per individual
    :param max_envs: The evaluator's ``max_envs``
    :return: How many episodes of every individual :class:`InProcessEvaluator` plays in one wave
    """
    return max(1, min(n_episodes, max_envs // population_size))


def transition_layout(lengths: np.ndarray, max_envs: int) -> tuple[np.ndarray, np.ndarray]:
    """
    Which episode and step each row of :meth:`InProcessEvaluator.evaluate`'s transitions comes from.

    :param lengths: Episode lengths of the evaluation, ``(population_size, n_episodes)``
    :param max_envs: The evaluator's ``max_envs``
    :return: Episode index and step index (0 for an episode's first transition) of every row
    """
    population_size, n_episodes = lengths.shape
    width = wave_width(population_size, n_episodes, max_envs)
    episodes, steps = [], []
    for first in range(0, n_episodes, width):
        wave = lengths[:, first : first + width]
        flat = wave.reshape(-1)
        env_of_row = np.repeat(np.arange(len(flat)), flat)
        step_of_row = np.arange(len(env_of_row)) - np.repeat(np.cumsum(flat) - flat, flat)
        order = np.lexsort((env_of_row, step_of_row))  # the rollout emits, at each step, the running envs in order
        episodes.append(first + env_of_row[order] % wave.shape[1])
        steps.append(step_of_row[order])
    return np.concatenate(episodes), np.concatenate(steps)


class InProcessEvaluator(PopulationEvaluator):
    """
    Evaluates the population in this process, in waves of at most ``max_envs`` envs, one forward pass per step.

    :param env_fn: Returns a new environment
    :param actor: Actor with the population's architecture
    :param max_envs: Upper bound on the number of environments alive at once
    """

    def __init__(self, env_fn: EnvFactory, actor: Actor, max_envs: int = 128) -> None:
        if max_envs < 1:
            raise ValueError(f"max_envs must be >= 1, got {max_envs}")
        self.env_fn = env_fn
        self.actor = StackedActor(actor)
        self.max_envs = max_envs
        self.envs: list[gym.Env] = []

    def _ensure_envs(self, n: int) -> None:
        while len(self.envs) < n:
            self.envs.append(self.env_fn())

    def _submit(self, request: EvaluationRequest) -> PendingEvaluation:
        return PendingEvaluation(self, self._evaluate(request))

    def _evaluate(self, request: EvaluationRequest) -> PopulationRollout:
        start = time.perf_counter()
        seeds, collect_transitions = request.seeds, request.collect_transitions
        population_size, n_episodes = seeds.shape
        per_wave = wave_width(population_size, n_episodes, self.max_envs)
        self._ensure_envs(population_size * per_wave)
        waves = [
            rollout_population(
                self.envs,
                self.actor,
                request.population,
                seeds[:, j : j + per_wave],
                request.normalizer,
                collect_transitions,
                request.max_episode_steps,
                request.horizon,
            )
            for j in range(0, n_episodes, per_wave)
        ]
        transitions = (
            Transitions.concatenate([w.transitions for w in waves if w.transitions is not None])
            if collect_transitions
            else None
        )
        return PopulationRollout(
            np.concatenate([w.returns for w in waves], axis=1),
            np.concatenate([w.lengths for w in waves], axis=1),
            transitions,
            time.perf_counter() - start,
            sum(w.n_cut for w in waves),
            *_horizon_parts(waves),
        )

    def close(self) -> None:
        for env in self.envs:
            env.close()
        self.envs = []


def _horizon_parts(waves: list[PopulationRollout]) -> tuple[np.ndarray | None, Observations | None]:
    """:return: The waves' ``horizon_cut`` and ``final_observations``, joined along the episodes (None: no horizon)"""
    if waves[0].horizon_cut is None:
        return None, None
    horizon_cut = np.concatenate([w.horizon_cut for w in waves if w.horizon_cut is not None], axis=1)
    parts = [w.final_observations for w in waves]
    return horizon_cut, map_observations(lambda *arrays: np.concatenate(arrays, axis=1), *parts)
