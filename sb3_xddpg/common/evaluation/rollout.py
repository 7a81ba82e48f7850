"""
The lockstep rollout of a population: every individual plays several episodes, all environments step together
and the actions of all individuals come from one batched forward pass per step
(:class:`~sb3_xddpg.common.population.StackedActor`).
"""

import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces

from sb3_xddpg.common.checks import check_int
from sb3_xddpg.common.evaluation.types import (
    IndividualEvaluationError,
    ObservationNormalizer,
    PopulationRollout,
    Transitions,
)
from sb3_xddpg.common.observations import empty_observations, index_observations, map_observations, stack_observations
from sb3_xddpg.common.population import StackedActor


class _StepRecord:
    """
    What every environment saw at every step of a lockstep rollout, in arrays with a leading time axis that
    double in length when full (the number of steps is not known in advance). Rows of environments that are
    not running stay zero; ``running[t, k]`` says which rows are real.
    """

    def __init__(self, n_envs: int, observation_space: spaces.Space, action_dim: int, capacity: int = 256) -> None:
        # Row t + 1: after step t; in the space's type (uint8 images stay uint8), a dict of arrays for a Dict space.
        self.observations = empty_observations(observation_space, (capacity + 1, n_envs))
        self.actions = np.zeros((capacity, n_envs, action_dim), dtype=np.float32)
        self.rewards = np.zeros((capacity, n_envs), dtype=np.float32)
        self.terminated = np.zeros((capacity, n_envs), dtype=bool)
        self.truncated = np.zeros((capacity, n_envs), dtype=bool)
        self.running = np.zeros((capacity, n_envs), dtype=bool)

    def ensure(self, n_steps: int) -> None:
        """Make room for ``n_steps`` steps."""
        capacity = len(self.rewards)
        if n_steps <= capacity:
            return

        def grow(old: np.ndarray) -> np.ndarray:
            new = np.zeros((len(old) + capacity, *old.shape[1:]), dtype=old.dtype)
            new[: len(old)] = old
            return new

        for name, old in list(vars(self).items()):
            setattr(self, name, map_observations(grow, old))


def _write_rows(row: int) -> Any:
    """:return: A function writing a batch of observations into row ``row`` of a record's array (for map_observations)"""

    def write(target: np.ndarray, value: np.ndarray) -> np.ndarray:
        # In the record's shape: a batch of Discrete observations comes as (n_envs,), is recorded as (n_envs, 1).
        target[row] = np.asarray(value).reshape(target.shape[1:])
        return target

    return write


def rollout_population(
    envs: list[gym.Env],
    actor: StackedActor,
    population: th.Tensor,
    seeds: np.ndarray,
    normalizer: ObservationNormalizer | None = None,
    collect_transitions: bool = True,
    max_episode_steps: int | None = None,
) -> PopulationRollout:
    """
    Play one episode per ``(individual, episode)`` pair, all in lockstep, with deterministic actions.

    Environment ``i * n_episodes + j`` plays episode ``j`` of individual ``i``, reset with ``seeds[i, j]``; an
    environment that finished its episode is not stepped again. The actions of all individuals come from one
    forward pass per step. Transitions come step by step, and within a step environment by environment.

    :param envs: At least ``population_size * n_episodes`` environments with the population's spaces
    :param actor: Stacked forward pass of the population's architecture
    :param population: ``(population_size, n_params)``
    :param seeds: Reset seeds, integer array of shape ``(population_size, n_episodes)``
    :param normalizer: Applied to observations before the forward pass (None: raw observations)
    :param collect_transitions: Whether to return the transitions
    :param max_episode_steps: Truncate every episode after this many steps, as a ``TimeLimit`` would (None: only
        the environment ends episodes); the budget rule of GA and X-DDPG uses it
    :return: Returns, lengths and transitions
    :raises IndividualEvaluationError: when an environment raises, naming the individual and the seed
    """
    start = time.perf_counter()
    population_size, n_episodes = seeds.shape
    n_envs = population_size * n_episodes
    if len(envs) < n_envs:
        raise ValueError(f"rollout_population needs {n_envs} environments, got {len(envs)}")
    check_max_episode_steps(max_episode_steps)
    # Every episode of the rollout starts at step 0, so the lockstep step is each episode's own step count.
    last_step = max_episode_steps - 1 if max_episode_steps is not None else -1
    action_space = envs[0].action_space
    assert isinstance(action_space, spaces.Box)
    # Actions are flat, as the actor outputs them and SB3's buffers store them; the env gets them in its shape.
    low, high = action_space.low.reshape(-1), action_space.high.reshape(-1)

    flat_seeds = seeds.reshape(-1)
    first = []
    for k, seed in enumerate(flat_seeds):
        try:
            first.append(envs[k].reset(seed=int(seed))[0])
        except Exception as error:
            raise IndividualEvaluationError(k // n_episodes, int(seed), error) from error
    record = _StepRecord(n_envs, envs[0].observation_space, low.shape[0])
    map_observations(_write_rows(0), record.observations, stack_observations(first))

    # The forward pass covers only the individuals with an episode still running, so the tail of a generation
    # (a few long episodes) does not pay for the whole population; the stack shrinks when one is done.
    stacked = actor.stack(population)
    alive = np.arange(population_size)
    episodes_left = np.full(population_size, n_episodes)
    running = list(range(n_envs))
    step = 0
    n_cut = 0
    while running:
        record.ensure(step + 1)
        record.running[step, running] = True
        inputs = index_observations(record.observations, step)
        if normalizer is not None:
            inputs = normalizer(inputs)
        inputs = map_observations(lambda array: array.reshape(population_size, n_episodes, *array.shape[1:]), inputs)
        actions = record.actions[step]
        if len(alive) == population_size:
            actions[:] = actor.forward(stacked, inputs).reshape(n_envs, -1)
        else:
            alive_inputs = index_observations(inputs, alive)
            actions.reshape(population_size, n_episodes, -1)[alive] = actor.forward(stacked, alive_inputs)
        # SB3's unscale_action, to the bit (even on [-1, 1], where it rounds, and in the space's float type): the
        # same actions as predict().
        env_actions = (low + 0.5 * (actions + 1.0) * (high - low)).reshape(n_envs, *action_space.shape)
        next_observations = index_observations(record.observations, step + 1)
        rewards = record.rewards[step]
        terminated, truncated = record.terminated[step], record.truncated[step]
        still_running = []
        shrink = False  # whether an individual played its last episode this step
        for k in running:
            try:
                obs, reward, term, trunc, _ = envs[k].step(env_actions[k])
            except Exception as error:
                raise IndividualEvaluationError(k // n_episodes, int(flat_seeds[k]), error) from error
            if isinstance(obs, dict):
                for key, value in obs.items():
                    next_observations[key][k] = value
            else:
                next_observations[k] = obs
            rewards[k] = reward
            if step == last_step and not (term or trunc):
                trunc = True
                n_cut += 1
            if term or trunc:
                terminated[k], truncated[k] = term, trunc
                individual = k // n_episodes
                episodes_left[individual] -= 1
                shrink = shrink or episodes_left[individual] == 0
            else:
                still_running.append(k)
        running = still_running
        step += 1
        if shrink and running:
            keep = np.flatnonzero(episodes_left[alive])
            stacked, alive = actor.select(stacked, keep), alive[keep]

    mask = record.running[:step]
    # Summed in time order in float64 (numpy reduces axis 0 row by row), as an episode loop would.
    returns = record.rewards[:step].astype(np.float64).sum(axis=0)
    lengths = mask.sum(axis=0)
    transitions = None
    if collect_transitions:
        terminated, truncated = record.terminated[:step][mask], record.truncated[:step][mask]
        transitions = Transitions(
            map_observations(lambda array: array[:step][mask], record.observations),
            map_observations(lambda array: array[1 : step + 1][mask], record.observations),
            record.actions[:step][mask],
            record.rewards[:step][mask],
            (terminated | truncated).astype(np.float32),
            (truncated & ~terminated).astype(np.float32),
            np.broadcast_to(np.repeat(np.arange(population_size), n_episodes), mask.shape)[mask],
        )
    return PopulationRollout(
        returns.reshape(population_size, n_episodes),
        lengths.reshape(population_size, n_episodes),
        transitions,
        time.perf_counter() - start,
        n_cut,
    )


def check_max_episode_steps(max_episode_steps: int | None) -> None:
    """:raises ValueError: unless ``max_episode_steps`` is None or >= 1"""
    if max_episode_steps is not None:
        check_int("max_episode_steps (or None)", max_episode_steps, low=1)
