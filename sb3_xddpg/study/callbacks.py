"""The study's measuring callbacks: their episodes count in no ``num_timesteps`` and no training time they report."""

from collections.abc import Iterable
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.td3.policies import Actor

from sb3_xddpg.common.evaluation import InProcessEvaluator, ObservationNormalizer
from sb3_xddpg.common.evaluation.envs import EnvFactory
from sb3_xddpg.common.evolution import EvolutionaryAlgorithm
from sb3_xddpg.common.genetic import fittest
from sb3_xddpg.common.population import actor_to_vector
from sb3_xddpg.common.results import ORIGINS, guided_rows
from sb3_xddpg.study.distribution import (
    QUANTILES,
    FitnessDistribution,
    distribution_seeds,
    env_factory,
    estimate_population_distributions,
    learner_actor,
    rollout_policy,
)
from sb3_xddpg.study.records import CsvWriter, StudyClock
from sb3_xddpg.xtd3.bridges import beaten_by_champion, beaten_by_elite, beaten_in_duel

DISTRIBUTION_COLUMNS = [
    "kind",
    "generation",
    "timesteps",
    "wall_s",
    "individual",
    "injected",
    "scalar_fitness",
    "n_episodes",
    "mean",
    "std",
    *(f"q{round(q * 100):02d}" for q in QUANTILES),
    "gap",
    "returns",
]
GENERATION_COLUMNS = [
    "generation",
    "timesteps",
    "wall_s",
    "mean_fitness",
    "best_fitness",
    "std_fitness",
    "champion_fitness",
    "injected_fitness",
    "injected_rank",
    "injected_beaten",
    "injected_beaten_by_elite",
    "injected_beaten_in_duel",
    "guided",
    "champion_origin",
    *(f"elites_{origin}" for origin in ORIGINS),
]
CURVE_COLUMNS = ["timesteps", "wall_s", "member", "generation", "n_episodes", "mean", "std", "returns"]


def elite_origins(origins: np.ndarray) -> dict[str, int]:
    """
    :param origins: The origins of a generation's elites (:data:`~sb3_xddpg.common.results.ORIGINS` codes)
    :return: How many of them come from each origin, as ``elites_<origin>``
    """
    return {f"elites_{origin}": int(np.sum(origins == code)) for code, origin in enumerate(ORIGINS)}


def best_in_history(fitness_history: Iterable[np.ndarray]) -> list[tuple[int, int]]:
    """
    The paper's "best individuals in evolution history": the fittest whose fitness is above every earlier one.

    :param fitness_history: Scalar fitness of each generation's individuals, in generation order
    :return: ``(generation index, individual row)`` of each record
    """
    records = []
    best = -np.inf
    for generation, fitness in enumerate(fitness_history):
        found = fittest(np.asarray(fitness, dtype=np.float64))
        if found is not None and found[1] > best:
            best = found[1]
            records.append((generation, found[0]))
    return records


class FitnessDistributionCallback(BaseCallback):
    """
    Tracks a :class:`~sb3_xddpg.GA` or :class:`~sb3_xddpg.XDDPG` run as the paper does: after each generation, the
    distribution of a new best in history (:func:`best_in_history`) and, at ``population_generations`` and at the
    end, of every individual. The gaps go to the logger (``study/``), the records to ``csv_path``, a row per
    generation to ``generations_path`` (:data:`GENERATION_COLUMNS`).

    :param n_episodes: Episodes per distribution (the paper: 50)
    :param csv_path: CSV file of the distribution records (None: none written)
    :param generations_path: CSV file of the per-generation records (None: none written)
    :param track_best: Whether to estimate the best-in-history individuals
    :param final_population: Whether to estimate the last generation's population when training ends
    :param population_generations: Generation indices at which to estimate the whole population too
    :param seed: Seed of the measurement episodes
    :param clock: Clock whose training time is reported (measurement time is taken out of it); None: own one
    :param verbose: Verbosity level (1: one line per record)
    """

    def __init__(
        self,
        n_episodes: int = 50,
        csv_path: str | None = None,
        generations_path: str | None = None,
        track_best: bool = True,
        final_population: bool = True,
        population_generations: Iterable[int] = (),
        seed: int = 0,
        clock: StudyClock | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        if n_episodes < 1:
            raise ValueError(f"n_episodes must be >= 1, got {n_episodes}")
        self.n_episodes = n_episodes
        self.track_best = track_best
        self.final_population = final_population
        self.population_generations = set(population_generations)
        self.seed = seed
        self.clock = clock if clock is not None else StudyClock()
        self._owns_clock = clock is None
        self.records = CsvWriter(csv_path, DISTRIBUTION_COLUMNS)
        self.generation_rows = CsvWriter(generations_path, GENERATION_COLUMNS)
        self.best_fitness = -np.inf
        self.history: list[dict[str, Any]] = []  # every record, also kept in memory
        self._seen_generation: int | None = None
        self._population_done: set[int] = set()
        self._restored_rng: dict[str, Any] | None = None

    def _init_callback(self) -> None:
        if not isinstance(self.model, EvolutionaryAlgorithm):
            raise TypeError(f"FitnessDistributionCallback needs a GA, XTD3 or XDDPG, got {type(self.model).__name__}")
        self._rng = np.random.default_rng(self.seed)
        if self._restored_rng is not None:
            self._rng.bit_generator.state = self._restored_rng
            self._restored_rng = None
        if self._owns_clock:
            self.clock.start()

    @property
    def _population_model(self) -> EvolutionaryAlgorithm:
        assert isinstance(self.model, EvolutionaryAlgorithm)  # checked in _init_callback
        return self.model

    def _on_training_start(self) -> None:
        self._seen_generation = self._population_model.generation

    def state_dict(self) -> dict[str, Any]:
        """:return: What a resumed run needs to go on measuring as this callback would have (see ``load_state_dict``)"""
        return dict(
            best_fitness=self.best_fitness,
            population_done=sorted(self._population_done),
            rng=self._rng.bit_generator.state,
        )

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """
        Continue from a checkpoint, before the resumed ``learn``: its measurement episodes go on from the same seeds.

        :param state: What ``state_dict`` returned
        """
        self.best_fitness = state["best_fitness"]
        self._population_done = set(state["population_done"])
        self._restored_rng = state["rng"]

    def _on_rollout_start(self) -> None:
        self._check_generation()  # before a checkpoint written at this rollout's start takes the files' sizes

    def _on_step(self) -> bool:
        self._check_generation()
        return True

    def _on_training_end(self) -> None:
        self._check_generation()
        result = self._population_model.last_generation
        if self.final_population and result is not None and result.generation not in self._population_done:
            self._record_population(result)

    def _check_generation(self) -> None:
        model = self._population_model
        if model.generation == self._seen_generation:
            return
        self._seen_generation = model.generation
        result = model.last_generation
        assert result is not None
        self.generation_rows.write(
            dict(
                generation=result.generation,
                timesteps=model.num_timesteps,
                wall_s=self.clock.training_seconds(),
                mean_fitness=float(np.nanmean(result.fitness)),
                best_fitness=float(np.nanmax(result.fitness)),
                std_fitness=float(np.nanstd(result.fitness)),
                champion_fitness=float(model.champion_fitness),
                injected_fitness=float(result.fitness[result.injected_index]) if result.injected_index is not None else "",
                injected_rank=result.injected_rank if result.injected_index is not None else "",
                injected_beaten=int(beaten_by_champion(result)) if result.injected_index is not None else "",
                injected_beaten_by_elite=int(beaten_by_elite(result)) if result.injected_index is not None else "",
                injected_beaten_in_duel=int(beaten_in_duel(result)) if result.injected_index is not None else "",
                guided=len(guided_rows(result.origins, model.n_elites)),
                champion_origin=ORIGINS[model.search.champion_origin] if model.champion_state.crowned else "",
                # A generation the budget cut keeps its whole population and selects no elites.
                **({} if result.cut_by_budget else elite_origins(result.origins[result.elites.numpy()])),
            )
        )
        if self.track_best:
            found = fittest(result.fitness)
            if found is not None and found[1] > self.best_fitness:
                row, self.best_fitness = found
                distribution = self._estimate(result.population[row : row + 1])[0]
                record = self._write("best", result, row, distribution)
                self.logger.record("study/best_gap", record["gap"])
                self.logger.record("study/best_true_mean", distribution.mean)
                self.logger.record("study/best_true_std", distribution.std)
        if result.generation in self.population_generations:
            self._record_population(result)

    def _record_population(self, result: Any) -> None:
        self._population_done.add(result.generation)
        distributions = self._estimate(result.population)
        gaps = [self._write("population", result, i, d)["gap"] for i, d in enumerate(distributions)]
        self.logger.record("study/population_gap_mean", float(np.nanmean(gaps)))

    def _estimate(self, population: th.Tensor) -> list[FitnessDistribution]:
        model = self._population_model
        with self.clock:
            return estimate_population_distributions(
                population, model.population_evaluator, self.n_episodes, self._rng, ObservationNormalizer.from_model(model)
            )

    def _write(self, kind: str, result: Any, row: int, distribution: FitnessDistribution) -> dict[str, Any]:
        scalar = float(result.fitness[row])
        record = dict(
            kind=kind,
            generation=result.generation,
            timesteps=self.model.num_timesteps,
            wall_s=self.clock.training_seconds(),
            individual=row,
            injected=int(result.injected_index == row),
            scalar_fitness=scalar,
            gap=distribution.gap(scalar),
            returns=distribution.returns,
            **distribution.summary(),
        )
        self.records.write(record)
        self.history.append(record)
        if self.verbose >= 1:
            print(
                f"[distribution] {kind} gen {result.generation} row {row}: scalar {scalar:.1f}, "
                f"{self.n_episodes}-episode mean {distribution.mean:.1f} +- {distribution.std:.1f}"
            )
        return record


class LearningCurveCallback(BaseCallback):
    """
    Learning curves for any SB3 algorithm: every ``eval_freq`` environment steps, and at the start and the end of
    training, each member (``agent``: the learner's actor or the policy, none for the GA; ``champion``) plays
    ``n_eval_episodes`` noise-free episodes, the same start states each time, a row per member in ``csv_path``.

    :param env: Env id or a function returning a new environment to evaluate in
    :param eval_freq: Environment steps between two evaluations
    :param n_eval_episodes: Episodes per member per evaluation
    :param csv_path: CSV file of the curve (None: none written)
    :param seed: Seed of the evaluation episodes
    :param clock: Clock whose training time is reported (measurement time is taken out of it); None: own one
    :param verbose: Verbosity level (1: one progress line per evaluation)
    """

    def __init__(
        self,
        env: str | EnvFactory,
        eval_freq: int,
        n_eval_episodes: int = 5,
        csv_path: str | None = None,
        seed: int = 0,
        clock: StudyClock | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        if eval_freq < 1:
            raise ValueError(f"eval_freq must be >= 1, got {eval_freq}")
        if n_eval_episodes < 1:
            raise ValueError(f"n_eval_episodes must be >= 1, got {n_eval_episodes}")
        self.env_fn = env_factory(env)
        self.eval_freq = eval_freq
        self.n_eval_episodes = n_eval_episodes
        self.seed = seed
        self.clock = clock if clock is not None else StudyClock()
        self._owns_clock = clock is None
        self.rows = CsvWriter(csv_path, CURVE_COLUMNS)
        self.history: list[dict[str, Any]] = []
        self.next_eval = 0
        self._evaluator: InProcessEvaluator | None = None
        self._last_timesteps = -1
        self._resumed = False

    def _init_callback(self) -> None:
        self.seeds = distribution_seeds(1, self.n_eval_episodes, self.seed)[0]
        if self._owns_clock:
            self.clock.start()
        template = self._template()
        if template is not None:
            self._evaluator = InProcessEvaluator(self.env_fn, template)

    def _template(self) -> Actor | None:
        if isinstance(self.model, EvolutionaryAlgorithm):
            return self.model.new_actor()
        return learner_actor(self.model)

    def _members(self) -> dict[str, Any]:
        """:return: ``{name: flat parameters (tensor) or SB3 policy}`` of what to evaluate now"""
        model = self.model
        members: dict[str, Any] = {}
        actor = learner_actor(model)
        if actor is not None:  # DDPG, AE-DDPG, X-DDPG: the learner's actor
            members["agent"] = actor_to_vector(actor)
        elif not isinstance(model, EvolutionaryAlgorithm):  # any other SB3 policy (ARS, ...), evaluated through predict()
            members["agent"] = model.policy
        if isinstance(model, EvolutionaryAlgorithm) and model.champion_state.crowned:
            members["champion"] = model.champion_state.params.detach().cpu()
        return members

    def evaluate(self) -> None:
        """Evaluate every member now and write their rows."""
        model: BaseAlgorithm = self.model
        if model.num_timesteps == self._last_timesteps:
            return
        self._last_timesteps = model.num_timesteps
        members = self._members()
        if not members:  # a GA before its first generation
            return
        normalizer = ObservationNormalizer.from_model(model)
        results: dict[str, np.ndarray] = {}
        with self.clock:
            rows = {k: v for k, v in members.items() if isinstance(v, th.Tensor)}
            if rows:
                assert self._evaluator is not None
                seeds = np.tile(self.seeds, (len(rows), 1))
                rollout = self._evaluator.evaluate(th.stack(list(rows.values())), seeds, normalizer, False)
                results.update({k: rollout.returns[i] for i, k in enumerate(rows)})
            for name, policy in members.items():
                if name not in results:
                    results[name] = rollout_policy(policy, self.env_fn, self.seeds, normalizer)[0]
        wall = self.clock.training_seconds()
        for name, returns in results.items():
            row = dict(
                timesteps=model.num_timesteps,
                wall_s=wall,
                member=name,
                generation=getattr(model, "generation", ""),
                n_episodes=len(returns),
                mean=float(np.mean(returns)),
                std=float(np.std(returns)),
                returns=returns,
            )
            self.rows.write(row)
            self.history.append(row)
            self.logger.record(f"study/eval_{name}_mean", row["mean"])
        if self.verbose >= 1:
            text = ", ".join(f"{k} {np.mean(v):.1f}" for k, v in results.items())
            print(f"[curve] {type(model).__name__} {model.num_timesteps} steps, {wall:.0f} s: {text}", flush=True)

    def state_dict(self) -> dict[str, Any]:
        """:return: What a resumed run needs to go on measuring as this callback would have (see ``load_state_dict``)"""
        return dict(next_eval=self.next_eval, last_timesteps=self._last_timesteps)

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """
        Continue from a checkpoint: the next evaluation comes when it would have (none at the resumed start).

        :param state: What ``state_dict`` returned
        """
        self.next_eval = state["next_eval"]
        self._last_timesteps = state["last_timesteps"]
        self._resumed = True

    def _on_training_start(self) -> None:
        if self._resumed:
            return
        self.next_eval = self.model.num_timesteps
        self._on_step()

    def _on_step(self) -> bool:
        if self.model.num_timesteps >= self.next_eval:
            self.evaluate()
            while self.next_eval <= self.model.num_timesteps:
                self.next_eval += self.eval_freq
        return True

    def _on_training_end(self) -> None:
        self.evaluate()
        if self._evaluator is not None:
            self._evaluator.close()
