"""The genetic search of GA and XTD3, ``model.search``: the population, its generator, evaluator and champion."""

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.td3.policies import Actor

from sb3_xddpg.common.budget import StepBudget, episode_limit
from sb3_xddpg.common.challenges import SELECTION_SEEDS, ChampionChallenges
from sb3_xddpg.common.champion import Champion
from sb3_xddpg.common.checks import GASettings
from sb3_xddpg.common.evaluation import ObservationNormalizer, PendingEvaluation, PopulationEvaluator, PopulationRollout
from sb3_xddpg.common.genetic import rank_fitness, reproduce
from sb3_xddpg.common.observations import Observations, index_observations
from sb3_xddpg.common.population import StackedActor, check_population, initial_population, vector_to_actor
from sb3_xddpg.common.results import (
    GUIDED,
    INITIAL,
    INJECTED,
    OFFSPRING,
    UNKNOWN,
    GenerationResult,
    guided_rows,
    injected_comparison,
)

#: ``value(rows, observations, steps)``: the value, discounted ``steps`` steps back to the episode's start, of the state
#: (unnormalized ``observations``, one per row) an episode of the actor ``rows`` (flat parameters) was cut at.
BootstrapValue = Callable[[th.Tensor, Observations, np.ndarray], np.ndarray]


class GeneticSearch(ChampionChallenges):
    """
    The population and the generation of a GA or an X-DDPG, ``model.search``, with its champion and generator.

    :param seed: The seed of ``rng``
    """

    def __init__(self, seed: int | None) -> None:
        self.generation = 0
        self.rng = np.random.default_rng(seed)
        self.generations_without_guided_elite = 0
        self.generations_since_challenge = 0

    def __getstate__(self) -> dict[str, Any]:
        return {
            "generation": self.generation,
            "rng": self.rng,
            "origins": self.origins,
            "champion_origin": self.champion_origin,
            "generations_without_guided_elite": self.generations_without_guided_elite,
            "generations_since_challenge": self.generations_since_challenge,
        }

    def setup(
        self,
        settings: GASettings,
        template: Actor,
        budget: StepBudget,
        make_evaluator: Callable[[], PopulationEvaluator],
        observations: Callable[[], ObservationNormalizer | None],
        make_actor: Callable[[], Actor],
    ) -> None:
        """
        Make the population state (``load`` then puts the saved tensors in place) and take what the search uses.

        :param settings: The GA's settings
        :param template: An actor of the population's architecture (the initial rows are made from it)
        :param budget: The step budget the search asks
        :param make_evaluator: Builds the population's evaluator (on first use, and after :meth:`close_evaluator`)
        :param observations: The observation normalization of the moment (the learner's frozen VecNormalize statistics)
        :param make_actor: Makes a new actor of the population's architecture (for :meth:`individual`)
        """
        self.settings, self.budget = settings, budget
        self._make_evaluator, self._observations, self._make_actor = make_evaluator, observations, make_actor
        self.population = initial_population(template, settings.population_size)
        self.fitness = th.full((settings.population_size,), th.nan, dtype=th.float64)
        self.champion = Champion(self.population[0])
        if not hasattr(self, "origins"):  # a new search: the initial population
            self.origins = np.full(settings.population_size, INITIAL, dtype=np.int8)
            self.champion_origin = INITIAL
        elif len(self.origins) != settings.population_size:  # a state saved without them
            self.origins = np.full(settings.population_size, UNKNOWN, dtype=np.int8)
        self.block_ids = StackedActor(template).block_ids()
        self._evaluator: PopulationEvaluator | None = None
        self.last_generation: GenerationResult | None = None

    @property
    def evaluator(self) -> PopulationEvaluator:
        """The evaluator of the population, built on first use."""
        if self._evaluator is None:
            self._evaluator = self._make_evaluator()
        return self._evaluator

    def close_evaluator(self) -> None:
        """Release the evaluation environments and workers (a later evaluation builds them again)."""
        if self._evaluator is not None:
            self._evaluator.close()
            self._evaluator = None

    def set_population(self, population: th.Tensor) -> None:
        """
        Replace the population by a copy of ``population``; its fitness is unknown (NaN) and its origins ``unknown``.

        :param population: The new rows, ``(population_size, n_params)`` (:func:`check_population`)
        :raises ValueError: naming ``population``; the population is then unchanged
        """
        check_population(population, tuple(self.population.shape))
        self.population = population.detach().to("cpu").clone(memory_format=th.contiguous_format)
        self.fitness = th.full_like(self.fitness, th.nan)
        self.origins = np.full(len(self.population), UNKNOWN, dtype=np.int8)

    def individual(self, params: th.Tensor, device: th.device | str) -> Actor:
        """
        :param params: Flat parameters, e.g. a row of ``population``
        :param device: The device of the actor
        :return: A new SB3 actor with a copy of these parameters
        """
        actor = self._make_actor().to(device)
        vector_to_actor(params, actor)
        return actor.eval()

    # A generation: start_generation, evaluate, finish_generation.

    def start_generation(self, injected: th.Tensor | None = None) -> tuple[int | None, np.ndarray]:
        """
        Inject ``injected`` into the last row and draw the seeds; the population must not change until it is finished.

        :param injected: Flat parameters of an actor to inject (the learner's in X-DDPG), or None
        :return: The row of the injected actor (None if none) and the seeds, ``(population_size, n_eval_episodes)``
        """
        size = self.settings.population_size
        injected_index = None
        if injected is not None:
            injected_index = size - 1
            self.population[injected_index] = injected.detach().to("cpu", th.float32)
            self.origins[injected_index] = INJECTED
        rows = 1 if self.settings.common_random_numbers else size
        seeds = self.rng.integers(*SELECTION_SEEDS, size=(rows, self.settings.n_eval_episodes))
        return injected_index, np.repeat(seeds, size // rows, axis=0)

    def guide_offspring(
        self, train: Callable[[th.Tensor], th.Tensor], fraction: float, *, patience: int = 0
    ) -> tuple[list[int], list[int]]:
        """
        Let ``train`` change the first ``fraction`` of the offspring rows (a non-finite result is not kept).

        :param train: Maps offspring rows ``(k, n_params)`` to their trained parameters
        :param fraction: The share of the offspring to train, in [0, 1]
        :param patience: Generations without a guided elite before the share falls to one row (0: never)
        :return: The rows trained (marked ``guided``), and the rows whose training gave non-finite parameters
        """
        first, last = self.settings.n_elites, self.settings.population_size - 1
        rows = list(range(first, first + min(round(fraction * (last - first)), last - first)))
        if patience and self.generations_without_guided_elite >= patience:
            rows = rows[:1]
        if not rows:
            return [], []
        trained = train(self.population[rows].clone()).detach().to("cpu", th.float32)
        finite = th.isfinite(trained).all(dim=1)
        guided = [row for row, ok in zip(rows, finite.tolist(), strict=True) if ok]
        self.population[guided] = trained[finite]
        self.origins[guided] = GUIDED
        return guided, sorted(set(rows) - set(guided))

    def submit(
        self, seeds: np.ndarray, collect_transitions: bool, max_steps: int | None, horizon: int | None = None
    ) -> PendingEvaluation:
        """
        :param seeds: What :meth:`start_generation` drew
        :param collect_transitions: Whether to keep the transitions
        :param max_steps: Steps the evaluation may take (None: no limit); its episodes are truncated to fit
        :param horizon: Steps after which its episodes are cut, for :meth:`finish_generation`'s ``value`` (None: whole)
        :return: The handle of the evaluation of every individual's ``n_eval_episodes`` episodes, without noise
        """
        return self.evaluator.submit(*self._request(seeds, collect_transitions, max_steps, horizon))

    def evaluate(
        self, seeds: np.ndarray, collect_transitions: bool, max_steps: int | None, horizon: int | None = None
    ) -> PopulationRollout:
        """:meth:`submit`, waiting for it; the parameters are :meth:`submit`'s."""
        return self.evaluator.evaluate(*self._request(seeds, collect_transitions, max_steps, horizon))

    def _request(
        self, seeds: np.ndarray, collect_transitions: bool, max_steps: int | None, horizon: int | None
    ) -> tuple[th.Tensor, np.ndarray, ObservationNormalizer | None, bool, int | None, int | None]:
        """:return: The evaluator's arguments for the population's evaluation (the parameters are :meth:`submit`'s)"""
        limit = episode_limit(max_steps, seeds.size)
        return self.population, seeds, self._observations(), collect_transitions, limit, horizon

    def finish_generation(
        self,
        rollout: PopulationRollout,
        injected_index: int | None,
        gradient_steps_during_evaluation: int = 0,
        max_steps: int | None = None,
        collect_transitions: bool = False,
        n_candidates: int = 1,
        score: Callable[[th.Tensor], th.Tensor] | None = None,
        *,
        num_timesteps: int,
        total_timesteps: int,
        value: BootstrapValue | None = None,
    ) -> GenerationResult:
        """
        The rest of a generation: fitness ranked, the champion challenged, the next population bred (none if cut).

        :param rollout: The evaluation of ``population``
        :param injected_index: What :meth:`start_generation` returned
        :param gradient_steps_during_evaluation: Gradient steps the learner took during the evaluation
        :param max_steps: The generation's step budget (None: no limit)
        :param collect_transitions: Whether the held-out episodes' transitions are kept too
        :param n_candidates: Children made per offspring row, of which ``score`` keeps the best (1: all are kept)
        :param score: The surrogate fitness of children (X-DDPG: the learner's critic), with ``n_candidates`` above 1
        :param num_timesteps: The steps so far (the evaluation's not counted yet)
        :param total_timesteps: The budget of ``learn`` (0: unknown)
        :param value: Values the episodes the evaluation's horizon cut (:func:`bootstrapped`; None: their returns)
        :return: What happened; also kept as ``last_generation``
        """
        rollout = bootstrapped(rollout, self.population, value)
        ranking = rank_fitness(th.as_tensor(rollout.fitness, dtype=th.float64))
        evaluated, evaluated_origins = self.population, self.origins.copy()
        cut, duel = rollout.n_cut > 0, None  # a cut generation keeps the population and the champion
        elites, parents = th.arange(self.settings.population_size), th.zeros((0, 2), dtype=th.long)
        if not cut:
            left = None if max_steps is None else max_steps - rollout.n_steps
            steps = (num_timesteps, total_timesteps)
            duel = self.challenge_champion(rollout, ranking, injected_index, left, collect_transitions, steps)
            elites, parents = self._reproduce(evaluated, ranking, rollout.fitness, n_candidates, score)
            self._count_guided_elites(evaluated_origins, elites)
        elite_known = self.generation > 0 and self.settings.n_elites > 0  # row 0 is the last selection's fittest
        result = GenerationResult(
            generation=self.generation,
            population=evaluated.clone(),
            fitness=rollout.fitness,
            ranking_fitness=ranking,
            rollout=rollout,
            injected_index=injected_index,
            elites=elites,
            parents=parents,
            gradient_steps_during_evaluation=gradient_steps_during_evaluation,
            held_out=[] if duel is None else duel.played,
            cut_by_budget=cut,
            **({} if cut else injected_comparison(self.champion, evaluated, ranking, injected_index, duel, elite_known)),
            origins=evaluated_origins,
            generations_since_challenge=self.generations_since_challenge,
        )
        self.origins, self.last_generation = self.origins.copy() if cut else self._next_origins(elites), result
        self.generation += 1
        return result

    def _reproduce(
        self,
        evaluated: th.Tensor,
        ranking: th.Tensor,
        fitness: np.ndarray,
        n_candidates: int,
        score: Callable[[th.Tensor], th.Tensor] | None,
    ) -> tuple[th.Tensor, th.Tensor]:
        """:return: The elites and each offspring's two parents, the population replaced by them (offspring fitness NaN)"""
        settings = self.settings
        next_population, elites, parents = reproduce(
            evaluated,
            ranking,
            n_elites=settings.n_elites,
            tournament_size=settings.tournament_size,
            crossover_prob=settings.crossover_prob,
            mutation_sigma=settings.mutation_sigma,
            mutation_rate=settings.mutation_rate,
            rng=self.rng,
            block_ids=self.block_ids,
            n_candidates=n_candidates,
            score=score,
        )
        self.population = next_population
        offspring = th.full((settings.population_size - settings.n_elites,), th.nan, dtype=th.float64)
        self.fitness = th.cat([th.as_tensor(fitness, dtype=th.float64)[elites], offspring])
        return elites, parents

    def _count_guided_elites(self, origins: np.ndarray, elites: th.Tensor) -> None:
        """Reset ``generations_without_guided_elite`` when a guided row is an elite, else add one if any was guided."""
        guided = guided_rows(origins, self.settings.n_elites)
        if guided.size:
            made_elite = bool(np.isin(guided, elites.numpy()).any())
            self.generations_without_guided_elite = 0 if made_elite else self.generations_without_guided_elite + 1

    def _next_origins(self, elites: th.Tensor) -> np.ndarray:
        """:return: The origins of the next population: the ``elites`` keep theirs, the rest are offspring"""
        offspring = np.full(self.settings.population_size - len(elites), OFFSPRING, dtype=np.int8)
        return np.concatenate([self.origins[elites.numpy()], offspring])


def bootstrapped(rollout: PopulationRollout, population: th.Tensor, value: BootstrapValue | None) -> PopulationRollout:
    """
    :param rollout: An evaluation of ``population``, with a horizon or not
    :param population: The evaluated rows
    :param value: Values the states the horizon cut episodes at (None: their returns stand)
    :return: ``rollout`` with ``bootstrap``: each cut episode's ``value`` (to be added to its return), 0 for the others
    """
    cut = rollout.horizon_cut
    if value is None or cut is None or not cut.any() or rollout.final_observations is None:
        return rollout
    individuals, episodes = np.nonzero(cut)
    observations = index_observations(rollout.final_observations, (individuals, episodes))
    bootstrap = np.zeros(rollout.returns.shape, dtype=np.float64)
    bootstrap[cut] = value(population[th.as_tensor(individuals)], observations, rollout.lengths[cut])
    return replace(rollout, bootstrap=bootstrap)
