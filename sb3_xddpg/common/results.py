"""What a generation and the final challenge did, and the log of a generation."""

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.logger import Logger

from sb3_xddpg.common.champion import Champion
from sb3_xddpg.common.evaluation import PopulationRollout, Transitions

#: Where a row of the population comes from (``model.search.origins``, ``model.search.champion_origin``): a row of the initial
#: population, an offspring of crossover and mutation, an offspring trained on the learner's critic, the learner's
#: injected actor (an elite keeps the origin it was born with), or unknown: a row set through ``model.population``, or
#: of a file saved before origins were kept (0.5.0, 0.6.0.dev0).
ORIGINS = ("initial", "offspring", "guided", "injected", "unknown")
INITIAL, OFFSPRING, GUIDED, INJECTED, UNKNOWN = range(len(ORIGINS))


def guided_rows(origins: np.ndarray, n_elites: int) -> np.ndarray:
    """
    :param origins: The origins of an evaluated population (its first ``n_elites`` rows are the elites, kept as born)
    :param n_elites: The elites kept per generation
    :return: The rows guided in this generation: the offspring rows marked ``guided``
    """
    return np.flatnonzero(origins[n_elites:] == GUIDED) + n_elites


@dataclass(frozen=True)
class Duel:
    """
    What a duel of challengers and the champion played and decided (:meth:`~sb3_xddpg.common.search.GeneticSearch.duel`).

    :param played: The held-out rollouts played
    :param trial_episodes: The trial episodes each row played whole (0: the trial decided nothing)
    :param crowned: The challenger crowned, None if none was
    :param trial_means: Each challenger's trial mean, as ``rank_fitness`` ranks it (empty: the trial decided nothing)
    :param champion_trial_mean: The champion's trial mean after the duel: a new one's, else the pooled (``-inf``: none)
    :param rows: The population rows of the challengers, in order (empty for the final challenge)
    :param trial_stds: Each challenger's trial standard deviation (``ddof=0``)
    :param unconfirmed: The trial's winner that a non-finite confirmation return kept from the crown (None: none)
    :param unconfirmed_returns: Its confirmation returns
    """

    played: list[PopulationRollout]
    trial_episodes: int = 0
    crowned: int | None = None
    trial_means: np.ndarray = field(default_factory=lambda: np.zeros(0))
    champion_trial_mean: float = -np.inf
    rows: list[int] = field(default_factory=list)
    trial_stds: np.ndarray = field(default_factory=lambda: np.zeros(0))
    unconfirmed: int | None = None
    unconfirmed_returns: list[float] = field(default_factory=list)

    def champion_beat(self, challenger: int) -> bool:
        """
        :param challenger: A challenger's index in the duel
        :return: Whether the trial decided and the champion after it (on as many episodes at least) beat this challenger
        """
        if not self.trial_episodes or self.crowned == challenger:
            return False
        return bool(self.champion_trial_mean > self.trial_means[challenger])


@dataclass
class GenerationResult:
    """
    What happened in one generation.

    :param generation: Index of the generation (0 for the first)
    :param population: The evaluated population, ``(population_size, n_params)``, before reproduction
    :param fitness: Scalar fitness of each individual (mean return, or episode value with a horizon; may hold NaN)
    :param ranking_fitness: ``fitness`` as selection ranks it (:func:`~sb3_xddpg.common.genetic.rank_fitness`)
    :param rollout: The evaluation: episode returns, lengths, transitions, time
    :param injected_index: Row of the injected DDPG actor in ``population``, or None
    :param elites: Rows of ``population`` kept unchanged in the next generation
    :param parents: Rows of ``population`` each offspring was made from, ``(n_offspring, 2)``
    :param origins: Where each evaluated row came from (:data:`ORIGINS`)
    :param champion_fitness: The champion's held-out mean, if crowned on held-out episodes and not the injected actor
    :param elite_fitness: The fitness of the first row, the last selection's fittest (None: no elite, or a cut)
    :param duel_injected_mean: The injected actor's trial mean in the generation's duel (None: no decided trial)
    :param duel_injected_episodes: Its trial episodes there (0: none)
    :param duel_injected_std: Their standard deviation (``ddof=0``)
    :param duel_champion_mean: The trial mean there of the champion after the duel (``-inf``: none)
    :param duel_champion_episodes: The champion's trial episodes behind that mean (pooled over its trials)
    :param duel_champion_std: Their standard deviation (``ddof=0``)
    :param gradient_steps_during_evaluation: Gradient steps the learner took during the evaluation (``async_generations``)
    :param held_out: The held-out evaluations of the champion's challengers and of the champion
    :param cut_by_budget: Whether the budget truncated some evaluation episodes (nothing then changes)
    :param generations_since_challenge: Generations since a challenge of the champion decided, after this one
    """

    generation: int
    population: th.Tensor
    fitness: np.ndarray
    ranking_fitness: th.Tensor
    rollout: PopulationRollout
    injected_index: int | None
    elites: th.Tensor
    parents: th.Tensor
    origins: np.ndarray
    champion_fitness: float = -np.inf
    elite_fitness: float | None = None
    duel_injected_mean: float | None = None
    duel_injected_episodes: int = 0
    duel_injected_std: float = 0.0
    duel_champion_mean: float = -np.inf
    duel_champion_episodes: int = 0
    duel_champion_std: float = 0.0
    gradient_steps_during_evaluation: int = 0
    held_out: list[PopulationRollout] = field(default_factory=list)
    cut_by_budget: bool = False
    generations_since_challenge: int = 0

    @property
    def held_out_cut(self) -> bool:
        """Whether the budget truncated some of the generation's held-out episodes (they then decide nothing)."""
        return any(r.n_cut for r in self.held_out)

    @property
    def n_steps(self) -> int:
        """Environment steps of the generation: its evaluation and its held-out episodes."""
        return self.rollout.n_steps + sum(r.n_steps for r in self.held_out)

    def transitions(self) -> Transitions | None:
        """:return: Every transition of the generation (evaluation, then held-out), or None if none was collected"""
        parts = [r.transitions for r in (self.rollout, *self.held_out) if r.transitions is not None]
        return Transitions.concatenate(parts) if parts else None

    @property
    def injected_fitness(self) -> float:
        """The injected actor's ranking fitness (``-inf`` without one): unbiased, as it was not selected."""
        return -np.inf if self.injected_index is None else float(self.ranking_fitness[self.injected_index])

    @property
    def injected_rank(self) -> int | None:
        """1 for the fittest individual of the generation, ``population_size`` for the weakest."""
        if self.injected_index is None:
            return None
        ranking = self.ranking_fitness
        return int((ranking > ranking[self.injected_index]).sum()) + 1

    @property
    def injected_survived(self) -> bool | None:
        """Whether the injected actor is an elite, i.e. enters the next generation unchanged."""
        if self.injected_index is None:
            return None
        return bool((self.elites == self.injected_index).any())

    @property
    def injected_parent_count(self) -> int | None:
        """How many times the injected actor was selected as a parent of an offspring."""
        if self.injected_index is None:
            return None
        return int((self.parents == self.injected_index).sum())


def injected_comparison(
    champion: Champion,
    evaluated: th.Tensor,
    ranking: th.Tensor,
    injected_index: int | None,
    duel: Duel | None,
    elite_known: bool,
) -> dict[str, Any]:
    """
    :param champion: The champion after the generation
    :param evaluated: The evaluated population
    :param ranking: Its ranking fitness
    :param injected_index: The injected actor's row (None: none)
    :param duel: The generation's duel, if one was played
    :param elite_known: Whether the first row is the last selection's fittest
    :return: The numbers the learner's bridges compare the injected actor by, as :class:`GenerationResult` fields
    """
    if injected_index is None:
        return {}
    rival = champion.crowned and champion.held_out and not th.equal(champion.params, evaluated[injected_index])
    numbers: dict[str, Any] = dict(champion_fitness=float(champion.fitness) if rival else -np.inf)
    if elite_known:
        numbers["elite_fitness"] = float(ranking[0])
    # The injected actor challenges first when it challenges.
    if duel is not None and duel.rows[:1] == [injected_index] and duel.trial_episodes and duel.crowned != 0:
        crowned = duel.crowned is not None
        numbers.update(
            duel_injected_mean=float(duel.trial_means[0]),
            duel_injected_episodes=duel.trial_episodes,
            duel_injected_std=float(duel.trial_stds[0]),
            duel_champion_mean=duel.champion_trial_mean,
            duel_champion_episodes=duel.trial_episodes if crowned else len(champion.trial_returns),
            duel_champion_std=float(duel.trial_stds[duel.crowned] if crowned else champion.trial_returns.std(correction=0)),
        )
    return numbers


@dataclass
class FinalChallenge:
    """
    The final challenge near the end of ``learn``: the learner's actor and the fittest elites duel the champion.

    :param timesteps: ``num_timesteps`` when it was played
    :param held_out: The held-out rollouts played (empty when none fitted the budget)
    :param crowned: Whether a challenger became the champion
    :param previous_champion: The champion's flat parameters before the challenge (None: there was none)
    :param trial_episodes: The held-out trial episodes each contestant played whole (0: the trial decided nothing)
    """

    timesteps: int
    held_out: list[PopulationRollout]
    crowned: bool
    previous_champion: th.Tensor | None
    trial_episodes: int = 0

    @property
    def n_steps(self) -> int:
        """Its env steps."""
        return sum(r.n_steps for r in self.held_out)

    def transitions(self) -> Transitions | None:
        """:return: Every transition of its held-out episodes, or None if none was collected"""
        parts = [r.transitions for r in self.held_out if r.transitions is not None]
        return Transitions.concatenate(parts) if parts else None


def record_generation(
    logger: Logger, result: GenerationResult, champion: Champion, champion_origin: int, eval_timesteps: int
) -> None:
    """
    Log a generation (the ``ga/`` keys).

    :param logger: The model's logger
    :param result: The generation
    :param champion: The champion after it
    :param champion_origin: Where the champion came from (:data:`ORIGINS`)
    :param eval_timesteps: The model's evaluation steps so far
    """
    finite = result.fitness[np.isfinite(result.fitness)]
    logger.record("ga/generation", result.generation)
    logger.record("ga/best_fitness", float(finite.max()) if len(finite) else float("nan"))
    logger.record("ga/mean_fitness", float(finite.mean()) if len(finite) else float("nan"))
    logger.record("ga/std_fitness", float(finite.std()) if len(finite) else float("nan"))
    logger.record("ga/n_invalid_fitness", int(len(result.fitness) - len(finite)))
    logger.record("ga/champion_fitness", float(champion.fitness))
    logger.record("ga/champion_generation", champion.generation)
    logger.record("ga/champion_episodes", len(champion.returns))
    logger.record("ga/champion_trial_episodes", len(champion.trial_returns))
    logger.record("ga/held_out_timesteps", sum(r.n_steps for r in result.held_out))
    logger.record("ga/cut_by_budget", int(result.cut_by_budget or result.held_out_cut))
    logger.record("ga/generations_since_challenge", result.generations_since_challenge)
    logger.record("ga/eval_timesteps", eval_timesteps)
    logger.record("ga/eval_time_s", result.rollout.seconds)
    logger.record("ga/eval_steps_per_s", result.rollout.n_steps / max(result.rollout.seconds, 1e-9))
    _record_horizon(logger, result.rollout)
    elites = result.origins[result.elites.numpy()]
    for code, origin in enumerate(ORIGINS):
        logger.record(f"ga/elites_{origin}", float(np.mean(elites == code)) if len(elites) else float("nan"))
    logger.record("ga/champion_origin", ORIGINS[champion_origin])
    if result.injected_index is not None:
        logger.record("ga/injected_fitness", float(result.fitness[result.injected_index]))
        logger.record("ga/injected_rank", result.injected_rank)
        logger.record("ga/injected_survived", int(bool(result.injected_survived)))
        logger.record("ga/injected_parent_count", result.injected_parent_count)


def _record_horizon(logger: Logger, rollout: PopulationRollout) -> None:
    """Log the episodes a horizon cut (``ga/fitness_horizon_cut``) and their bootstrap mean (``ga/fitness_bootstrap_mean``)."""
    if rollout.horizon_cut is None:
        return
    logger.record("ga/fitness_horizon_cut", rollout.n_horizon_cut)
    if rollout.bootstrap is not None and rollout.n_horizon_cut:
        logger.record("ga/fitness_bootstrap_mean", float(rollout.bootstrap[rollout.horizon_cut].mean()))


def record_final_challenge(logger: Logger, result: FinalChallenge, champion: Champion) -> None:
    """
    :param logger: The model's logger
    :param result: The final challenge
    :param champion: The champion after it
    """
    logger.record("ga/final_challenge_timesteps", result.n_steps)
    logger.record("ga/final_trial_episodes", result.trial_episodes)
    logger.record("ga/final_crowned", int(result.crowned))
    logger.record("ga/cut_by_budget", int(any(r.n_cut for r in result.held_out)))
    logger.record("ga/champion_fitness", float(champion.fitness))
