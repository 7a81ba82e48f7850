"""The lockstep rollout of a population: all envs step together, all the actions from one forward pass per step."""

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
    """What every env saw at every step of a lockstep rollout, in arrays that double when full (``running``: real rows)."""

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
    horizon: int | None = None,
) -> PopulationRollout:
    """
    Play one episode per ``(individual, episode)`` pair in lockstep, deterministic: env ``i * n_episodes + j`` plays
    episode ``j`` of individual ``i``, reset with ``seeds[i, j]``; transitions come step by step, env by env.

    :param envs: At least ``population_size * n_episodes`` environments with the population's spaces
    :param actor: Stacked forward pass of the population's architecture
    :param population: ``(population_size, n_params)``
    :param seeds: Reset seeds, integer array of shape ``(population_size, n_episodes)``
    :param normalizer: Applied to observations before the forward pass (None: raw observations)
    :param collect_transitions: Whether to return the transitions
    :param max_episode_steps: Truncate every episode after this many steps, as a ``TimeLimit`` would (None: no limit)
    :param horizon: Cut every episode after this many steps in the same way, counted apart (``horizon_cut``), and
        return the observations episodes ended on (None: no horizon; X-DDPG's ``fitness_horizon``)
    :return: Returns, lengths and transitions
    :raises IndividualEvaluationError: when an environment raises, naming the individual and the seed
    """
    start = time.perf_counter()
    population_size, n_episodes = seeds.shape
    n_envs = population_size * n_episodes
    if len(envs) < n_envs:
        raise ValueError(f"rollout_population needs {n_envs} environments, got {len(envs)}")
    check_max_episode_steps(max_episode_steps)
    check_max_episode_steps(horizon, "horizon")
    lockstep = _Lockstep(envs, actor, population, seeds, normalizer, max_episode_steps, horizon)
    lockstep.run()
    return lockstep.result(collect_transitions, start)


class _Lockstep:
    """A lockstep rollout under way (of :func:`rollout_population`'s arguments); built, it has reset every env."""

    def __init__(
        self,
        envs: list[gym.Env],
        actor: StackedActor,
        population: th.Tensor,
        seeds: np.ndarray,
        normalizer: ObservationNormalizer | None,
        max_episode_steps: int | None,
        horizon: int | None = None,
    ) -> None:
        self.envs, self.actor, self.normalizer = envs, actor, normalizer
        self.population_size, self.n_episodes = seeds.shape
        self.n_envs = self.population_size * self.n_episodes
        self.flat_seeds = seeds.reshape(-1)
        # Every episode of the rollout starts at step 0, so the lockstep step is each episode's own step count. The
        # horizon cuts when it is within the budget's limit (a cut at both is the horizon's: the budget holds it).
        limits = [limit for limit in (max_episode_steps, horizon) if limit is not None]
        self.last_step = min(limits) - 1 if limits else -1
        self.horizon = horizon
        self.horizon_cuts = horizon is not None and (max_episode_steps is None or horizon <= max_episode_steps)
        self.horizon_cut = np.zeros(self.n_envs, dtype=bool)
        action_space = envs[0].action_space
        assert isinstance(action_space, spaces.Box)
        self.action_shape = action_space.shape
        # Actions are flat, as the actor outputs them and SB3's buffers store them; the env gets them in its shape.
        self.low, self.high = action_space.low.reshape(-1), action_space.high.reshape(-1)
        self.record = self._reset(envs[0].observation_space)
        # The forward pass covers only the individuals with an episode still running, so the tail of a generation
        # (a few long episodes) does not pay for the whole population; the stack shrinks when one is done.
        self.stacked = actor.stack(population)
        self.alive = np.arange(self.population_size)
        self.episodes_left = np.full(self.population_size, self.n_episodes)
        self.running = list(range(self.n_envs))
        self.step = 0
        self.n_cut = 0

    def _error(self, k: int, error: Exception) -> IndividualEvaluationError:
        """:return: The error naming the individual env ``k`` plays and its episode's seed"""
        return IndividualEvaluationError(k // self.n_episodes, int(self.flat_seeds[k]), error)

    def _reset(self, observation_space: spaces.Space) -> _StepRecord:
        """:return: A record whose row 0 holds the first observations, env ``k`` reset with flat seed ``k``"""
        first = []
        for k, seed in enumerate(self.flat_seeds):
            try:
                first.append(self.envs[k].reset(seed=int(seed))[0])
            except Exception as error:
                raise self._error(k, error) from error
        record = _StepRecord(self.n_envs, observation_space, self.low.shape[0])
        map_observations(_write_rows(0), record.observations, stack_observations(first))
        return record

    def run(self) -> None:
        """Step the running environments together until every episode has ended."""
        while self.running:
            self.record.ensure(self.step + 1)
            self.record.running[self.step, self.running] = True
            shrink = self._step_envs(self._act())
            self.step += 1
            if shrink and self.running:
                keep = np.flatnonzero(self.episodes_left[self.alive])
                self.stacked, self.alive = self.actor.select(self.stacked, keep), self.alive[keep]

    def _act(self) -> np.ndarray:
        """:return: This step's actions (one forward pass of the individuals still playing, recorded), as the envs take them"""
        population_size, n_episodes = self.population_size, self.n_episodes
        inputs = index_observations(self.record.observations, self.step)
        if self.normalizer is not None:
            inputs = self.normalizer(inputs)
        inputs = map_observations(lambda array: array.reshape(population_size, n_episodes, *array.shape[1:]), inputs)
        actions = self.record.actions[self.step]
        if len(self.alive) == population_size:
            actions[:] = self.actor.forward(self.stacked, inputs).reshape(self.n_envs, -1)
        else:
            alive_inputs = index_observations(inputs, self.alive)
            actions.reshape(population_size, n_episodes, -1)[self.alive] = self.actor.forward(self.stacked, alive_inputs)
        # SB3's unscale_action, to the bit (even on [-1, 1], where it rounds, and in the space's float type): the
        # same actions as predict().
        return (self.low + 0.5 * (actions + 1.0) * (self.high - self.low)).reshape(self.n_envs, *self.action_shape)

    def _step_envs(self, env_actions: np.ndarray) -> bool:
        """:return: Whether an individual played its last episode, every running env stepped once and the ended dropped"""
        next_observations = index_observations(self.record.observations, self.step + 1)
        still_running = []
        shrink = False
        for k in self.running:
            if self._step_env(k, env_actions[k], next_observations):
                individual = k // self.n_episodes
                self.episodes_left[individual] -= 1
                shrink = shrink or self.episodes_left[individual] == 0
            else:
                still_running.append(k)
        self.running = still_running
        return shrink

    def _step_env(self, k: int, action: np.ndarray, next_observations: Any) -> bool:
        """:return: Whether env ``k``'s episode ended (cut at the step limit), its step recorded"""
        try:
            obs, reward, term, trunc, _ = self.envs[k].step(action)
        except Exception as error:
            raise self._error(k, error) from error
        if isinstance(obs, dict):
            for key, value in obs.items():
                next_observations[key][k] = value
        else:
            next_observations[k] = obs
        self.record.rewards[self.step, k] = reward
        if self.step == self.last_step and not (term or trunc):
            trunc = True  # marked as a TimeLimit marks it: the critic bootstraps there
            if self.horizon_cuts:
                self.horizon_cut[k] = True
            else:
                self.n_cut += 1
        if term or trunc:
            self.record.terminated[self.step, k], self.record.truncated[self.step, k] = term, trunc
            return True
        return False

    def result(self, collect_transitions: bool, start: float) -> PopulationRollout:
        """:return: Returns, lengths and transitions of the finished rollout, begun at ``time.perf_counter()`` ``start``"""
        mask = self.record.running[: self.step]
        # Summed in time order in float64 (numpy reduces axis 0 row by row), as an episode loop would.
        returns = self.record.rewards[: self.step].astype(np.float64).sum(axis=0)
        lengths = mask.sum(axis=0)
        transitions = self._transitions(mask) if collect_transitions else None
        shape = (self.population_size, self.n_episodes)
        horizon_cut, final_observations = None, None
        if self.horizon is not None:
            horizon_cut = self.horizon_cut.reshape(shape)
            # Row lengths[k] of the record: what environment k observed after its episode's last step.
            final_observations = map_observations(
                lambda array: array[lengths, np.arange(self.n_envs)].reshape(*shape, *array.shape[2:]),
                self.record.observations,
            )
        return PopulationRollout(
            returns.reshape(shape),
            lengths.reshape(shape),
            transitions,
            time.perf_counter() - start,
            self.n_cut,
            horizon_cut,
            final_observations,
        )

    def _transitions(self, mask: np.ndarray) -> Transitions:
        """:return: The transitions where ``mask[t, k]`` (env ``k`` running at step ``t``), step by step"""
        step, record = self.step, self.record
        terminated, truncated = record.terminated[:step][mask], record.truncated[:step][mask]
        individuals = np.repeat(np.arange(self.population_size), self.n_episodes)
        return Transitions(
            map_observations(lambda array: array[:step][mask], record.observations),
            map_observations(lambda array: array[1 : step + 1][mask], record.observations),
            record.actions[:step][mask],
            record.rewards[:step][mask],
            (terminated | truncated).astype(np.float32),
            (truncated & ~terminated).astype(np.float32),
            np.broadcast_to(individuals, mask.shape)[mask],
        )


def check_max_episode_steps(max_episode_steps: int | None, name: str = "max_episode_steps") -> None:
    """:raises ValueError: naming ``name``, unless ``max_episode_steps`` is None or >= 1"""
    if max_episode_steps is not None:
        check_int(f"{name} (or None)", max_episode_steps, low=1)
