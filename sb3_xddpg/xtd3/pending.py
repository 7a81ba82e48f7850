"""When X-DDPG's generations come: the interval that follows the learner, and a generation in flight."""

from dataclasses import dataclass

import numpy as np

from sb3_xddpg.common.budget import async_evaluation_steps
from sb3_xddpg.common.evaluation import PendingEvaluation
from sb3_xddpg.common.search import GeneticSearch


def next_generation_interval(interval: int, bounds: tuple[int, int], learner_won: bool) -> int:
    """:param interval: The explorer steps between the last two generations
    :param bounds: ``generation_freq_bounds``, ``(low, high)``
    :param learner_won: Whether the injected actor ranked among the ``max(1, n_elites)`` fittest
    :return: The next interval: doubled when the learner won, halved when it lost, within the bounds"""
    low, high = bounds
    return min(high, max(low, interval * 2 if learner_won else interval // 2))


@dataclass
class PendingGeneration:
    """A generation whose evaluation runs in the workers (``async_generations``), folded in later."""

    evaluation: PendingEvaluation
    injected_index: int | None  # row of the injected actor (what ``start_generation`` returned)
    n_updates_at_submission: int  # the learner's gradient steps when it was submitted
    max_steps: int  # the steps its evaluation and held-out episodes may take
    explorer_allowance: int  # the explorer steps meanwhile: the budget left at submission less ``max_steps``
    explorer_timesteps_at_submission: int

    def allowance_spent(self, explorer_timesteps: int, n_envs: int) -> bool:
        """:param explorer_timesteps: The model's ``explorer_timesteps`` now
        :param n_envs: Explorer steps one more step of the VecEnv takes
        :return: Whether one more explorer step would pass ``explorer_allowance``"""
        return explorer_timesteps - self.explorer_timesteps_at_submission + n_envs > self.explorer_allowance

    @classmethod
    def submit(
        cls,
        search: GeneticSearch,
        seeds: np.ndarray,
        injected_index: int | None,
        collect_transitions: bool,
        max_steps: int,
        expected_cost: int | None,
        n_updates: int,
        explorer_timesteps: int,
        horizon: int | None = None,
    ) -> "PendingGeneration":
        """Submit the evaluation ``search.start_generation`` set up (:func:`~.async_evaluation_steps` splits the steps).

        :param search: The search
        :param seeds: What ``start_generation`` drew
        :param injected_index: What it returned
        :param collect_transitions: Whether the evaluation keeps its transitions
        :param max_steps: The steps the generation and the explorers meanwhile may take
        :param expected_cost: The generation's expected cost (None: unknown)
        :param n_updates: The learner's gradient step count now
        :param explorer_timesteps: The model's ``explorer_timesteps`` now
        :param horizon: Steps after which its episodes are cut (``fitness_horizon``; None: whole episodes)"""
        evaluation_steps = async_evaluation_steps(max_steps, expected_cost)
        evaluation = search.submit(seeds, collect_transitions, evaluation_steps, horizon)
        return cls(evaluation, injected_index, n_updates, evaluation_steps, max_steps - evaluation_steps, explorer_timesteps)
