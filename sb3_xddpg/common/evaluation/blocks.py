"""What the process and Ray evaluators share: the population's episodes in blocks, one per worker, merged back."""

import copy
import os
import time
from abc import abstractmethod
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.td3.policies import Actor

from sb3_xddpg.common.checks import check_float, check_int
from sb3_xddpg.common.evaluation.envs import EnvFactory
from sb3_xddpg.common.evaluation.failures import BlockFailure, evaluation_failed, sendable_error
from sb3_xddpg.common.evaluation.in_process import InProcessEvaluator, transition_layout, wave_width
from sb3_xddpg.common.evaluation.types import (
    EvaluationRequest,
    ObservationNormalizer,
    PendingEvaluation,
    PopulationEvaluator,
    PopulationRollout,
    Transitions,
)
from sb3_xddpg.common.observations import Observations, map_observations


def split_population(population_size: int, n_episodes: int, n_blocks: int) -> list[tuple[slice, slice]]:
    """
    Split the ``(population_size, n_episodes)`` grid into at most ``n_blocks`` rectangles, individuals first.

    :param population_size: Number of individuals
    :param n_episodes: Episodes per individual
    :param n_blocks: Number of workers
    :return: ``(individuals, episodes)`` slices, one pair per block, none empty
    """
    n_row_blocks = min(population_size, n_blocks)
    n_col_blocks = max(1, min(n_episodes, n_blocks // n_row_blocks))
    rows = np.array_split(np.arange(population_size), n_row_blocks)
    cols = np.array_split(np.arange(n_episodes), n_col_blocks)
    return [(slice(r[0], r[-1] + 1), slice(c[0], c[-1] + 1)) for r in rows for c in cols]


@dataclass
class _Submission:
    """What a worker evaluator needs to put the blocks of a submitted evaluation back together."""

    start: float
    blocks: list[tuple[slice, slice]]
    population_size: int
    n_episodes: int
    collect_transitions: bool


class BlockWorker:
    """
    What runs inside a worker: an :class:`InProcessEvaluator` kept alive between generations.

    :param env_fn: Returns a new environment
    :param actor: Actor with the population's architecture
    :param max_envs: Upper bound on the environments the worker keeps alive at once
    """

    def __init__(self, env_fn: EnvFactory, actor: Actor, max_envs: int) -> None:
        # One worker per core: more torch threads per worker would only compete with the other workers.
        th.set_num_threads(1)
        self.evaluator = InProcessEvaluator(env_fn, actor, max_envs)

    def where(self) -> tuple[str, int]:
        """:return: Host name and process id, to name the worker in errors."""
        return os.uname().nodename, os.getpid()

    def evaluate(
        self,
        population: np.ndarray,
        seeds: np.ndarray,
        normalizer: ObservationNormalizer | None,
        collect_transitions: bool,
        max_episode_steps: int | None,
        horizon: int | None = None,
    ) -> PopulationRollout:
        """
        Evaluate one block (its individuals' rows and their seeds), as :meth:`InProcessEvaluator.evaluate`.

        :param population: The block's parameter rows
        :param seeds: Their episodes' reset seeds
        :param normalizer: The learner's frozen observation statistics, or None
        :param collect_transitions: Whether to record the transitions
        :param max_episode_steps: Steps after which an episode is cut (None: no limit)
        :param horizon: Steps after which an episode is cut as a horizon cut (None: none)
        :return: The block's rollout
        :raises Exception: what the evaluation raised, made sendable (:func:`~.failures.sendable_error`)
        """
        try:
            return self.evaluator.evaluate(
                th.from_numpy(population), seeds, normalizer, collect_transitions, max_episode_steps, horizon
            )
        except Exception as error:
            sendable = sendable_error(error)
            if sendable is error:
                raise
            raise sendable from error

    def close(self) -> None:
        self.evaluator.close()


class BlockParallelEvaluator(PopulationEvaluator):
    """
    What the process and Ray evaluators share: block ``w`` to worker ``w``, merged into the in-process result.

    :param env_fn: Returns a new environment (must be picklable by cloudpickle: an env id lambda, a function)
    :param actor: Actor with the population's architecture
    :param n_workers: Number of workers
    :param max_envs: Upper bound on the environments alive at once in each worker
    :param timeout: Seconds an evaluation may take from its submission (None: no limit), after which a silent worker
        is named in the error and replaced
    """

    def __init__(
        self, env_fn: EnvFactory, actor: Actor, n_workers: int, max_envs: int = 128, timeout: float | None = None
    ) -> None:
        check_int("n_workers", n_workers, low=1)
        check_int("max_envs", max_envs, low=1)
        if timeout is not None:
            check_float("timeout (or None: no limit)", timeout, low=0.0, low_open=True)  # 0: every evaluation times out
        self.timeout = timeout
        self._deadline: float | None = None
        self.env_fn = env_fn
        # A CPU copy, so that a learner on a GPU sends no CUDA tensors to the workers.
        self.actor = copy.deepcopy(actor).to("cpu")
        self.n_workers = n_workers
        self.max_envs = max_envs

    @abstractmethod
    def _send(self, tasks: list[tuple[np.ndarray, np.ndarray]], options: tuple[Any, ...]) -> None:
        """Hand block ``w`` (``tasks[w]``: rows and seeds) to worker ``w``, with :meth:`BlockWorker.evaluate`'s ``options``."""

    def _abandon(self) -> None:
        """Forget an evaluation that was interrupted, so that none of its answers reaches a later one."""

    @abstractmethod
    def _blocks_ready(self) -> bool:
        """:return: Whether every worker of the sent blocks has answered (or died)."""

    @abstractmethod
    def _receive(self) -> list[PopulationRollout | BlockFailure]:
        """:return: For each sent block, its result or its failure (waits for them)."""

    def _submit(self, request: EvaluationRequest) -> PendingEvaluation:
        start = time.perf_counter()
        seeds, collect_transitions = request.seeds, request.collect_transitions
        population_size, n_episodes = seeds.shape
        params = request.population.detach().to("cpu", th.float32).numpy()
        blocks = split_population(population_size, n_episodes, self.n_workers)
        tasks = [(params[rows], np.ascontiguousarray(seeds[rows, cols])) for rows, cols in blocks]
        try:
            self._send(tasks, (request.normalizer, collect_transitions, request.max_episode_steps, request.horizon))
        except BaseException:
            self._abandon()
            raise
        # From the moment the workers have their blocks: starting a pool (imports, envs) does not count.
        self._deadline = None if self.timeout is None else time.perf_counter() + self.timeout
        return PendingEvaluation(self, context=_Submission(start, blocks, population_size, n_episodes, collect_transitions))

    def pending_ready(self, pending: PendingEvaluation) -> bool:
        return self._blocks_ready()

    def pending_result(self, pending: PendingEvaluation) -> PopulationRollout:
        submission: _Submission = pending.context
        try:
            outcomes = self._receive()
        except BaseException:
            # Interrupted (Ctrl-C, a signal, a timeout): the workers may still answer this evaluation, and a later
            # one would read those answers as its own. Drop them with the workers.
            self._abandon()
            raise
        blocks = submission.blocks
        failures = [(block, o) for block, o in zip(blocks, outcomes, strict=True) if isinstance(o, BlockFailure)]
        if failures:
            raise evaluation_failed(failures)
        rollouts = [o for o in outcomes if isinstance(o, PopulationRollout)]
        shape = (submission.population_size, submission.n_episodes)
        returns = np.empty(shape, dtype=np.float64)
        lengths = np.empty(shape, dtype=np.int64)
        for (rows, cols), rollout in zip(blocks, rollouts, strict=True):
            returns[rows, cols] = rollout.returns
            lengths[rows, cols] = rollout.lengths
        transitions = self._merge_transitions(blocks, rollouts, *shape) if submission.collect_transitions else None
        n_cut = sum(rollout.n_cut for rollout in rollouts)
        seconds = time.perf_counter() - submission.start
        return PopulationRollout(returns, lengths, transitions, seconds, n_cut, *_merge_horizon(blocks, rollouts, shape))

    def _merge_transitions(
        self, blocks: list[tuple[slice, slice]], rollouts: list[PopulationRollout], population_size: int, n_episodes: int
    ) -> Transitions:
        """Concatenate the blocks' transitions and sort them into the order InProcessEvaluator emits them in."""
        individuals, episodes, steps = [], [], []
        for (rows, cols), rollout in zip(blocks, rollouts, strict=True):
            episode, step = transition_layout(rollout.lengths, self.max_envs)
            assert rollout.transitions is not None
            individuals.append(rollout.transitions.individuals + rows.start)
            episodes.append(episode + cols.start)
            steps.append(step)
        merged = Transitions.concatenate([r.transitions for r in rollouts if r.transitions is not None])
        merged.individuals = np.concatenate(individuals)
        episode, step = np.concatenate(episodes), np.concatenate(steps)
        # In process the rows come wave by wave, then step by step, then by individual and episode.
        wave = episode // wave_width(population_size, n_episodes, self.max_envs)
        order = np.lexsort((episode, merged.individuals, step, wave))
        return merged.take(order)


def _merge_horizon(
    blocks: list[tuple[slice, slice]], rollouts: list[PopulationRollout], shape: tuple[int, int]
) -> tuple[np.ndarray | None, Observations | None]:
    """:return: The blocks' ``horizon_cut`` and ``final_observations`` put back in the population's grid (None: none)"""
    if rollouts[0].final_observations is None:
        return None, None
    horizon_cut = np.zeros(shape, dtype=bool)
    final = map_observations(lambda array: np.zeros((*shape, *array.shape[2:]), array.dtype), rollouts[0].final_observations)
    for (rows, cols), rollout in zip(blocks, rollouts, strict=True):
        assert rollout.horizon_cut is not None
        horizon_cut[rows, cols] = rollout.horizon_cut

        def write(target: np.ndarray, block: np.ndarray, rows: slice = rows, cols: slice = cols) -> np.ndarray:
            target[rows, cols] = block
            return target

        map_observations(write, final, rollout.final_observations)
    return horizon_cut, final
