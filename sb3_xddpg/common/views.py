"""The model's views of its search's and budget's state (:class:`SearchViews`), as SB3 users read them."""

import numpy as np
import torch as th

from sb3_xddpg.common.budget import StepBudget
from sb3_xddpg.common.champion import Champion
from sb3_xddpg.common.evaluation import PopulationEvaluator
from sb3_xddpg.common.results import FinalChallenge, GenerationResult
from sb3_xddpg.common.search import GeneticSearch


class SearchViews:
    """The views of :class:`~sb3_xddpg.common.evolution.EvolutionaryAlgorithm`, read-only but ``population``."""

    search: GeneticSearch
    budget: StepBudget
    num_timesteps: int
    _total_timesteps: int
    # Whether learn() has been called on the model (a file saved before it was kept: whether its budget was set).
    _learn_called: bool = False

    @property
    def population(self) -> th.Tensor:
        """The population, ``(population_size, n_params)``, a row per individual in ``actor.parameters()`` order."""
        return self.search.population

    @population.setter
    def population(self, population: th.Tensor) -> None:
        """
        Set the population (to seed it, say) to a copy of ``population``, its fitness NaN and its origins ``unknown``.

        :param population: A float32 tensor of the population's shape, of finite values (:func:`~.check_population`)
        :raises ValueError: naming ``population`` and what is allowed; the population is then unchanged
        """
        self.search.set_population(population)

    @property
    def population_fitness(self) -> th.Tensor:
        """The last scalar fitness of each row (NaN for an offspring not evaluated yet, and for a row that was set)."""
        return self.search.fitness

    @property
    def champion_state(self) -> Champion:
        """The champion and its record (:class:`~sb3_xddpg.common.champion.Champion`)."""
        return self.search.champion

    @property
    def champion_params(self) -> th.Tensor:
        """The champion's flat parameters (``champion_state.params``)."""
        return self.search.champion.params

    @property
    def champion_fitness(self) -> th.Tensor:
        """The mean of ``champion_returns`` (``champion_state.fitness``), ``-inf`` before a champion is crowned."""
        return self.search.champion.fitness

    @property
    def champion_returns(self) -> th.Tensor:
        """The held-out returns ``champion_fitness`` is the mean of (``champion_state.returns``)."""
        return self.search.champion.returns

    @property
    def champion_trial_returns(self) -> th.Tensor:
        """The champion's pooled held-out trial returns (``champion_state.trial_returns``)."""
        return self.search.champion.trial_returns

    @property
    def champion_generation(self) -> int:
        """The generation the champion was crowned in, -1 before any (``champion_state.generation``)."""
        return self.search.champion.generation

    @property
    def generation(self) -> int:
        """The generations run so far."""
        return self.search.generation

    @property
    def ga_rng(self) -> np.random.Generator:
        """The generator all genetic randomness comes from (``search.rng``)."""
        return self.search.rng

    @property
    def n_elites(self) -> int:
        """The individuals that survive a generation unchanged: ``round(elite_fraction * population_size)``."""
        return self.search.settings.n_elites

    @property
    def last_generation(self) -> GenerationResult | None:
        """The last generation this process ran (or folded in), None before one."""
        return self.search.last_generation

    @property
    def final_challenge(self) -> FinalChallenge | None:
        """The final challenge of the last ``learn``, None if it played none."""
        return self.budget.final_challenge

    @property
    def population_evaluator(self) -> PopulationEvaluator:
        """The evaluator of the population (the object; ``evaluator`` names its kind), built on first use."""
        return self.search.evaluator

    @property
    def eval_timesteps(self) -> int:
        """Environment steps of the evaluations, the population's and the held-out episodes'."""
        return self.budget.eval_timesteps

    @property
    def held_out_timesteps(self) -> int:
        """Environment steps of the held-out episodes (the champion rule)."""
        return self.budget.held_out_timesteps

    @property
    def explorer_timesteps(self) -> int:
        """Environment steps of the explorers: ``num_timesteps`` but ``eval_timesteps`` (0 for a GA)."""
        return self.num_timesteps - self.budget.eval_timesteps

    # Why no champion is crowned.

    def no_champion_reason(self) -> str:
        """:return: Why no champion has been crowned yet, and the budget that would have held one"""
        last = self.search.last_generation
        if not self.learn_called:
            return "learn() has not been called yet"
        if last is None and self.generation > 0:
            return f"none of its {self.generation} generations, all run before it was saved, crowned one"
        if last is None:
            return f"learn() ran no generation{self._first_generation_budget()}"
        if last.cut_by_budget:
            return (
                f"the budget cut generation {last.generation} ({last.rollout.n_cut} of its {last.rollout.returns.size} "
                f"episodes truncated), and a cut generation crowns no one{self._next_generation_budget()}; if the env's "
                "episodes never end, wrap it in gymnasium.wrappers.TimeLimit"
            )
        if not np.isfinite(last.fitness).any():
            return f"no individual of generation {last.generation} had a finite fitness (the env's returns were not finite)"
        if last.held_out_cut:
            return (
                f"the budget cut the held-out episodes that crown a champion in generation {last.generation}"
                f"{self._next_generation_budget()}"
            )
        if last.held_out:
            return f"no challenger of generation {last.generation} had a finite held-out mean return"
        return (
            f"the held-out episodes that crown a champion did not fit the budget left after generation {last.generation}"
            f"{self._next_generation_budget()}"
        )

    @property
    def total_timesteps(self) -> int:
        """The budget the last ``learn`` worked to, in env steps (SB3's ``_total_timesteps``)."""
        return self._total_timesteps

    @property
    def learn_called(self) -> bool:
        """Whether ``learn`` has been called on the model (``learn(0)`` included), here or before it was saved."""
        return self._learn_called or self._total_timesteps > 0

    def _first_generation_budget(self) -> str:
        """:return: What budget a first generation needs, as the end of :meth:`no_champion_reason`'s sentence"""
        return self.budget.first_generation_hint(None)

    def _next_generation_budget(self) -> str:
        """:return: The budget one more whole generation needs, as the end of :meth:`no_champion_reason`'s sentence"""
        cost = self.budget.expected_generation_cost()
        return "" if cost is None else f" (a budget of about {self.num_timesteps + cost} env steps would hold one more)"
