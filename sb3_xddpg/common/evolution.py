"""
The genetic search shared by :class:`~sb3_xddpg.GA` and :class:`~sb3_xddpg.XTD3` (so XDDPG): the generation and its state,
kept on the algorithm (so SB3's save / load handle it), and the challenges of the champion. What it may spend is
:mod:`~sb3_xddpg.common.budget`'s, the champion's record :mod:`~sb3_xddpg.common.champion`'s, what a generation did
and its log :mod:`~sb3_xddpg.common.results`'s, and what ``load`` says :mod:`~sb3_xddpg.common.loading`'s.
"""

import warnings
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, Protocol, cast

import cloudpickle
import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.td3.policies import Actor

from sb3_xddpg.common.budget import BudgetMixin, episode_limit
from sb3_xddpg.common.champion import SAVED_TENSORS as CHAMPION_TENSORS
from sb3_xddpg.common.champion import Champion
from sb3_xddpg.common.checks import GA_ARGUMENTS, check_ga_args
from sb3_xddpg.common.evaluation import (
    ObservationNormalizer,
    PopulationEvaluator,
    PopulationRollout,
    check_evaluator_args,
    make_evaluator,
)
from sb3_xddpg.common.evaluation.envs import EnvFactory, check_no_running_statistics, checked_population_env_factory
from sb3_xddpg.common.genetic import rank_fitness, reproduce
from sb3_xddpg.common.loading import CheckedLoadMixin, check_loaded_population
from sb3_xddpg.common.population import StackedActor, initial_population, vector_to_actor
from sb3_xddpg.common.results import FinalChallenge, GenerationResult, record_generation

# Torch variables of the genetic search, saved in ``pytorch_variables.pth`` (loadable with weights_only=True).
# Zips saved before the champion had its own object hold the champion as "champion_params", "champion_fitness",
# "champion_returns", "champion_trial_returns" and an int "champion_generation" in their data: SB3's load puts the
# tensors back through the read-only properties of these names, and _setup_population takes the int.
POPULATION_VARIABLES = ["population", "population_fitness", *CHAMPION_TENSORS]

# Reset seeds of the evaluations that select (GA fitness) and of the held-out episodes that choose and estimate
# the champion come from disjoint ranges, so that no held-out episode was ever seen by selection.
SELECTION_SEEDS = (0, 2**31 - 1)
HELD_OUT_SEEDS = (2**31, 2**32 - 1)


class ActorMaker(Protocol):
    """A policy that makes actors of the population's architecture (SB3's ``TD3Policy``, :class:`~sb3_xddpg.ga.GAPolicy`)."""

    def make_actor(self) -> Actor: ...


if TYPE_CHECKING:
    _Host = BaseAlgorithm
else:
    _Host = object


class EvolutionMixin(BudgetMixin, CheckedLoadMixin):
    """
    Population state and the generation loop, mixed into an SB3 algorithm (``class GA(EvolutionMixin,
    BaseAlgorithm)``, ``class XTD3(EvolutionMixin, AETD3)``, which XDDPG specializes).

    **The contract with the host class.** The host is a ``BaseAlgorithm`` (the mixin uses its ``num_timesteps``,
    ``env``, ``seed``, ``device``, ``logger``, spaces, ``_vec_normalize_env``, ``set_env`` and ``load``), and its
    ``policy`` has ``make_actor()`` (:class:`ActorMaker`). It calls :meth:`_init_evolution` in its constructor,
    before ``_setup_model``, and :meth:`_setup_population` from ``_setup_model``. The mixin owns its save hooks:
    ``_excluded_save_params`` and ``_get_torch_save_params`` add its state to the host's through ``super()``.

    State kept on the algorithm (saved and restored by SB3's ``save`` / ``load``): ``population``
    ``(population_size, n_params)``, ``population_fitness`` (last scalar fitness of each row, NaN for an
    offspring not evaluated yet), ``champion_state`` (the :class:`~sb3_xddpg.common.champion.Champion`: its
    params, returns, trial returns, fitness and generation, also readable as ``champion_params``,
    ``champion_returns``, ``champion_trial_returns``, ``champion_fitness`` and ``champion_generation``),
    ``generation``, ``ga_rng`` (the generator all genetic randomness comes from), and the step counts of
    :class:`~sb3_xddpg.common.budget.BudgetMixin`.

    **The champion** (``model.champion``, what a user deploys) is chosen on held-out episodes, never by the
    scalar fitness selection used (see :meth:`challenge_champion`); with ``champion_eval_episodes=0`` it is
    instead the individual with the highest scalar fitness ever seen (the paper's "best in history", an
    overestimate: its fitness is the largest of many noisy means).
    """

    population_size: int
    n_eval_episodes: int
    elite_fraction: float
    tournament_size: int
    crossover_prob: float
    mutation_sigma: float
    mutation_rate: float
    n_champion_candidates: int
    champion_eval_episodes: int
    champion_budget: float
    common_random_numbers: bool
    population_env: Any
    evaluator: str
    n_eval_workers: int | None
    eval_timeout: float | None
    population: th.Tensor
    population_fitness: th.Tensor
    champion_state: Champion
    generation: int
    ga_rng: np.random.Generator | None
    _population_evaluator: PopulationEvaluator | None

    def _rng(self) -> np.random.Generator:
        """:return: The generator all genetic randomness comes from (``ga_rng``, made by :meth:`_setup_population`)"""
        assert self.ga_rng is not None, "_setup_population() has not run"
        return self.ga_rng

    def new_actor(self) -> Actor:
        """:return: A new actor of the architecture every individual has (both SB3's TD3Policy and GAPolicy make one)."""
        policy = cast(ActorMaker, self.policy)  # SB3 types it as a BasePolicy
        return policy.make_actor()

    def _init_evolution(self, args: Mapping[str, Any]) -> None:
        """
        Store the GA's arguments under their own names (load and rl-zoo3 rely on it) and validate them.

        :param args: The constructor's arguments by name (its ``locals()``), holding every one of
            :data:`~sb3_xddpg.common.checks.GA_ARGUMENTS`
        """
        for name in GA_ARGUMENTS:
            setattr(self, name, args[name])
        self._check_evolution_settings()
        # The counters, here only: load() restores the saved ones after this and before _setup_model().
        self.generation = 0
        self._init_step_counters()
        self.last_generation: GenerationResult | None = None
        self.final_challenge: FinalChallenge | None = None
        self.ga_rng = None
        self._population_evaluator = None

    def _check_evolution_settings(self) -> None:
        """
        Validate the genetic hyperparameters as the model holds them: at construction, and again when ``load``
        has restored them (its ``custom_objects`` and a saved file's data bypass the constructor).

        :raises ValueError: naming the offending parameter and the allowed range
        """
        check_ga_args(vars(self))
        check_evaluator_args(self.evaluator, self.n_eval_workers, self.eval_timeout)

    @property
    def n_elites(self) -> int:
        return round(self.elite_fraction * self.population_size)

    def _setup_population(self) -> None:
        """Create the population state; ``load`` overwrites the tensors afterwards with the saved ones."""
        self._check_evolution_settings()  # again, for load()
        if self.env is not None:
            self._population_env_factory()  # fail here, not at the first generation
        template = self.new_actor()
        self.population = initial_population(template, self.population_size)
        self.population_fitness = th.full((self.population_size,), th.nan, dtype=th.float64)
        self.champion_state = Champion(self.population[0])
        legacy_generation = self.__dict__.pop("champion_generation", None)  # a zip saved before Champion (see above)
        if legacy_generation is not None:
            self.champion_state._generation = th.tensor(legacy_generation, dtype=th.int64)
        # Kept when load() restored it before calling _setup_model(), so a loaded run continues its sequence.
        if self.ga_rng is None:
            self.ga_rng = np.random.default_rng(self.seed)
        self._block_ids = StackedActor(template).block_ids()

    def _population_env_factory(self) -> EnvFactory:
        """
        :return: How to make the population's envs: ``population_env`` (None: copies of the training env) seen
            through the training env's observation wrappers (see :mod:`sb3_xddpg.common.evaluation.envs`)
        :raises ValueError: if they cannot be made, their spaces differ from the model's, or they or the training
            env keep running statistics across episodes (see
            :func:`~sb3_xddpg.common.evaluation.envs.checked_population_env_factory`)
        """
        return checked_population_env_factory(self.population_env, self.env, self.observation_space, self.action_space)

    def set_env(self, env: Any, force_reset: bool = True) -> None:
        """
        SB3's ``set_env``; the population's envs follow the new env (they are made again at the next generation).

        :param env: The new environment, with the model's spaces
        :param force_reset: Whether to reset the env before the next ``learn`` (see SB3)
        :raises ValueError: if it keeps running statistics across episodes (see :func:`check_no_running_statistics`);
            the model keeps its env
        """
        check_no_running_statistics(env, "The training env")
        super().set_env(env, force_reset)
        self.close_population_evaluator()

    @classmethod
    def load(
        cls,
        path: Any,
        env: Any = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs: Any,
    ) -> Any:
        """
        SB3's ``load`` (refusing a file of another kind of model, see
        :class:`~sb3_xddpg.common.loading.CheckedLoadMixin`), then a check that the saved population fits the model's
        hyperparameters and architecture.

        :raises ValueError: if the file holds another kind of model (naming it), or if the saved population, fitness
            or champion has the wrong shape
        """
        model = super().load(path, env, device, custom_objects, print_system_info, force_reset, **kwargs)
        check_loaded_population(model, path)
        return model

    def close_population_evaluator(self) -> None:
        """Release the evaluation environments and workers (a later generation builds them again)."""
        if self._population_evaluator is not None:
            self._population_evaluator.close()
            self._population_evaluator = None

    def _excluded_save_params(self) -> list[str]:
        # The evaluator, its workers and the last generation's rollouts are rebuilt, not saved.
        unpicklable = []
        if self.population_env is not None and not isinstance(self.population_env, str):
            try:
                cloudpickle.dumps(self.population_env)
            except Exception as error:
                warnings.warn(
                    f"population_env={self.population_env!r} cannot be pickled ({type(error).__name__}: {error}): it is "
                    f"left out of the saved model, which loads with copies of its env for the population unless you "
                    f"pass it again: {type(self).__name__}.load(path, population_env=...)"
                )
                unpicklable.append("population_env")
        return [
            *unpicklable,
            *super()._excluded_save_params(),
            "_population_evaluator",
            "_progress_bar",
            "_callbacks",
            "_block_ids",
            "last_generation",
            "final_challenge",  # the record of a learn call's end
        ]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, variables = super()._get_torch_save_params()
        return state_dicts, [*variables, *POPULATION_VARIABLES]

    @property
    def population_evaluator(self) -> PopulationEvaluator:
        """The evaluator of the population (the object; ``evaluator`` names its kind), built on first use."""
        if self._population_evaluator is None:
            self._population_evaluator = self._make_population_evaluator(self._population_env_factory())
        return self._population_evaluator

    def _make_population_evaluator(self, env_fn: EnvFactory) -> PopulationEvaluator:
        """:return: A new evaluator of the kind ``evaluator`` names, playing the envs ``env_fn`` makes"""
        return make_evaluator(self.evaluator, env_fn, self.new_actor(), self.n_eval_workers, self.eval_timeout)

    def final_challengers(self) -> th.Tensor:
        """
        :return: The rows that may challenge the champion at the end of ``learn``, best first: the population's
            fittest elites by their last scalar fitness (``population_fitness``), ``n_champion_candidates`` at most,
            the champion left out, ``(n, n_params)``; :meth:`final_challenge_size` says how many of them play
        """
        fitness = self.population_fitness
        order = [int(i) for i in th.argsort(fitness, descending=True, stable=True) if th.isfinite(fitness[i])]
        rows = [i for i in order if not th.equal(self.population[i], self.champion_state.params)]
        return self.population[rows[: self.n_champion_candidates]].clone()

    def _keeps_transitions(self) -> bool:
        """:return: Whether held-out episodes outside a generation keep their transitions (XDDPG's genetic memory)"""
        return False

    def play_final_challenge(self, total_timesteps: int) -> FinalChallenge:
        """
        The deployed-policy rule: the first :meth:`final_challenge_size` of :meth:`final_challengers` and the
        champion duel (:meth:`duel`) within the budget left, their trial lengthened by rounds of one more episode
        each while what is left of ``champion_budget * total_timesteps`` allows; its episodes count as environment
        steps. Played once per ``learn``, when :meth:`final_challenge_due` (a ``learn`` that a callback stops, or
        whose budget never had room for it, plays none).

        :param total_timesteps: The budget ``learn`` works to
        :return: What happened; also kept as ``self.final_challenge``
        """
        before = self.champion_state.params
        previous = before.clone() if self.champion_state.crowned else None
        challengers = self.final_challengers()[: self.final_challenge_size(total_timesteps) or 0]
        played: list[PopulationRollout] = []
        trial_episodes = 0
        if len(challengers):
            allowance = int(self.champion_budget * total_timesteps) - self.held_out_timesteps
            played, trial_episodes = self.duel(
                challengers, self.steps_left(total_timesteps), self._keeps_transitions(), allowance
            )
        start = self.num_timesteps
        n_steps = sum(r.n_steps for r in played)
        self._count_evaluation_steps(0, n_steps)
        crowned = self.champion_state.params is not before
        self.final_challenge = FinalChallenge(start, played, crowned, previous, trial_episodes)
        self.logger.record("ga/final_challenge_timesteps", n_steps)
        self.logger.record("ga/final_trial_episodes", trial_episodes)
        self.logger.record("ga/final_crowned", int(self.final_challenge.crowned))
        self.logger.record("ga/cut_by_budget", int(any(r.n_cut for r in played)))
        self.logger.record("ga/champion_fitness", float(self.champion_state.fitness))
        return self.final_challenge

    def run_generation(
        self, injected: th.Tensor | None = None, collect_transitions: bool = False, max_steps: int | None = None
    ) -> GenerationResult:
        """
        One generation: (i) ``injected`` (if given) replaces the last row of the population, which holds the
        offspring of the weakest selected parent and is never an elite; (ii) every individual plays
        ``n_eval_episodes`` episodes without noise and its scalar fitness is the mean return; (iii) the champion
        is challenged (:meth:`challenge_champion`), then elites survive unchanged and the rest is replaced by
        offspring (tournament selection, crossover, Gaussian mutation).

        A NaN or infinite fitness ranks below every finite one (see :func:`~sb3_xddpg.common.genetic.rank_fitness`),
        is never the champion, and is counted in the log (``ga/n_invalid_fitness``).

        Every evaluation step, held-out episodes included, counts in ``num_timesteps``.

        :param injected: Flat parameters of an actor to inject (the DDPG actor in X-DDPG), or None
        :param collect_transitions: Whether the result should hold the evaluation transitions
        :param max_steps: Environment steps the generation may take at most (None: no limit); episodes are
            truncated to fit it (see :meth:`generation_can_start`)
        :return: What happened; also kept as ``self.last_generation``
        """
        injected_index, seeds = self.start_generation(injected)
        rollout = self.population_evaluator.evaluate(
            self.population,
            seeds,
            ObservationNormalizer.from_model(self),
            collect_transitions,
            episode_limit(max_steps, seeds.size),
        )
        return self.finish_generation(rollout, injected_index, max_steps=max_steps, collect_transitions=collect_transitions)

    def start_generation(self, injected: th.Tensor | None = None) -> tuple[int | None, np.ndarray]:
        """
        Step (i) of :meth:`run_generation`: inject ``injected`` and draw the evaluation seeds. The population must
        not change until :meth:`finish_generation` receives its evaluation. With ``common_random_numbers`` every
        row gets the same seeds (episode ``j`` of every individual starts from the same state), so that the
        differences of fitness selection acts on are differences of policy, not of luck in the start states.

        :param injected: Flat parameters of an actor to inject, or None
        :return: The row of the injected actor (None if none) and the seeds, ``(population_size, n_eval_episodes)``
        """
        injected_index = None
        if injected is not None:
            injected_index = self.population_size - 1
            self.population[injected_index] = injected.detach().to("cpu", th.float32)
        rows = 1 if self.common_random_numbers else self.population_size
        seeds = self._rng().integers(*SELECTION_SEEDS, size=(rows, self.n_eval_episodes))
        return injected_index, np.repeat(seeds, self.population_size // rows, axis=0)

    def finish_generation(
        self,
        rollout: PopulationRollout,
        injected_index: int | None,
        gradient_steps_during_evaluation: int = 0,
        max_steps: int | None = None,
        collect_transitions: bool = False,
    ) -> GenerationResult:
        """
        Step (iii) of :meth:`run_generation`, given the evaluation of the population :meth:`start_generation` left.

        :param rollout: The evaluation of ``self.population``
        :param injected_index: What :meth:`start_generation` returned
        :param gradient_steps_during_evaluation: Gradient steps the learner took during the evaluation
        :param max_steps: The generation's step budget given to :meth:`run_generation` (None: no limit)
        :param collect_transitions: Whether the held-out episodes' transitions are kept too
        :return: What happened; also kept as ``self.last_generation``
        """
        fitness = rollout.fitness
        ranking = rank_fitness(th.as_tensor(fitness, dtype=th.float64))
        evaluated = self.population
        cut = rollout.n_cut > 0
        held_out: list[PopulationRollout] = []
        if cut:
            # Truncated episodes say little about an individual: keep the population and the champion as they are.
            elites, parents = th.arange(self.population_size), th.zeros((0, 2), dtype=th.long)
        else:
            left = None if max_steps is None else max_steps - rollout.n_steps
            held_out = self.challenge_champion(rollout, ranking, injected_index, left, collect_transitions)
            next_population, elites, parents = reproduce(
                evaluated,
                ranking,
                n_elites=self.n_elites,
                tournament_size=self.tournament_size,
                crossover_prob=self.crossover_prob,
                mutation_sigma=self.mutation_sigma,
                mutation_rate=self.mutation_rate,
                rng=self._rng(),
                block_ids=self._block_ids,
            )
            self.population = next_population
            offspring = th.full((self.population_size - self.n_elites,), th.nan, dtype=th.float64)
            self.population_fitness = th.cat([th.as_tensor(fitness, dtype=th.float64)[elites], offspring])
        result = GenerationResult(
            self.generation,
            evaluated.clone(),
            fitness,
            ranking,
            rollout,
            injected_index,
            elites,
            parents,
            gradient_steps_during_evaluation,
            held_out,
            cut,
        )
        self.generation += 1
        self._count_evaluation_steps(rollout.n_steps, result.n_steps - rollout.n_steps)
        self.last_generation = result
        self.last_generation_timesteps = result.n_steps
        if not cut:
            self.longest_episode = max(self.longest_episode, int(np.max(rollout.lengths)))
        record_generation(self.logger, result, self.champion_state, self.eval_timesteps)
        return result

    def champion_candidates(self, ranking: th.Tensor, injected_index: int | None) -> list[int]:
        """
        :param ranking: Ranking fitness of the evaluated population (see :func:`~sb3_xddpg.common.genetic.rank_fitness`)
        :param injected_index: Row of the injected DDPG actor, or None
        :return: The rows that challenge the champion: the injected actor (if its fitness is finite), then the
            fittest others, ``n_champion_candidates`` rows in all, none with a non-finite fitness
        """
        order = [int(i) for i in th.sort(ranking, descending=True, stable=True).indices if th.isfinite(ranking[i])]
        if injected_index is not None and injected_index in order:
            order.remove(injected_index)
            order.insert(0, injected_index)
        return order[: self.n_champion_candidates]

    def challenge_champion(
        self,
        rollout: PopulationRollout,
        ranking: th.Tensor,
        injected_index: int | None,
        max_steps: int | None,
        collect_transitions: bool,
    ) -> list[PopulationRollout]:
        """
        Choose the champion on held-out episodes (``champion_eval_episodes > 0``), or by the highest scalar
        fitness ever seen (``champion_eval_episodes == 0``, no extra episode).

        With held-out episodes, in a generation whose challenge fits ``champion_budget`` (always the first that
        has no champion yet; later, while the held-out steps so far and the challenge's expected cost stay within
        ``champion_budget`` of all the evaluation steps so far, so that with 1.0 every generation challenges): the
        :meth:`champion_candidates` and the champion play
        ``champion_eval_episodes`` trial episodes each, from seeds selection never uses. The champion's trial returns
        are pooled with its earlier ones (``champion_trial_returns``). The candidate with the best trial mean takes
        the champion's place if that mean beats the champion's pooled trial mean; it then plays
        ``champion_eval_episodes`` fresh episodes, which start its ``champion_returns`` (whose mean is
        ``champion_fitness``), and every later generation it keeps the title it plays ``champion_eval_episodes``
        more for them. These episodes decide nothing: not who is crowned (the trials did), nor how long the
        champion stays (its trial pool does). So ``champion_fitness`` is an unbiased estimate of the champion's
        mean return: neither the overestimate a maximum of noisy means is, nor the one a champion's own pooled
        returns become when champions whose pool is low by chance are dethroned first and lucky ones stay.
        Held-out episodes count as environment steps; truncated by the budget, they decide nothing.

        :param rollout: The generation's evaluation of ``self.population``
        :param ranking: Its ranking fitness (see :func:`~sb3_xddpg.common.genetic.rank_fitness`)
        :param injected_index: Row of the injected DDPG actor, or None
        :param max_steps: Steps the held-out episodes may take (None: no limit)
        :param collect_transitions: Whether the held-out rollouts keep their transitions
        :return: The held-out rollouts played
        """
        champion = self.champion_state
        if self.champion_eval_episodes == 0:
            best = int(th.argmax(ranking))
            returns = self._selection_returns(rollout, best)
            champion.crown_if_fitter(self.population[best], returns, ranking[best], self.generation)
            return []
        candidates = [
            row
            for row in self.champion_candidates(ranking, injected_index)
            if not (champion.crowned and th.equal(self.population[row], champion.params))  # it plays as the champion
        ]
        # The champion plays twice (its trial and its estimate), and a new champion once more (its estimate).
        if not candidates or (champion.crowned and not self._champion_budget_allows(len(candidates) + 3, rollout)):
            return []
        played, trial_episodes = self.duel(
            th.stack([self.population[row] for row in candidates]), max_steps, collect_transitions
        )
        if not trial_episodes and not champion.crowned:  # (a trial that decides nothing crowns no one)
            # No held-out episode fits the budget yet: until one does, the best scalar fitness stands in.
            best = candidates[int(th.argmax(ranking[candidates]))]
            champion.crown(self.population[best], self._selection_returns(rollout, best), self.generation)
        return played

    @staticmethod
    def _selection_returns(rollout: PopulationRollout, row: int) -> th.Tensor:
        """:return: The returns of ``row`` in the generation's evaluation, as float64"""
        return th.as_tensor(rollout.returns[row], dtype=th.float64)

    def duel(
        self,
        challengers: th.Tensor,
        max_steps: int | None,
        collect_transitions: bool,
        allowance: int | None = None,
    ) -> tuple[list[PopulationRollout], int]:
        """
        The challengers and the champion (if there is one) play ``champion_eval_episodes`` held-out trial episodes
        each, and the champion plays as many estimate episodes; the champion's trial and estimate returns are pooled
        with its earlier ones. The challenger with the best trial mean is crowned if that mean beats the champion's
        pooled trial mean (any finite mean when there is no champion), after ``champion_eval_episodes`` fresh
        episodes that start its ``champion_returns`` (see :meth:`challenge_champion`).

        With an ``allowance`` (the final challenge), the trial goes on in rounds of one more held-out episode per
        row while a round, priced at the longest episode of the trial so far, fits the allowance left after the
        new champion's ``champion_eval_episodes`` (priced at :meth:`_episode_length_estimate`); a round that the
        budget cuts decides nothing and ends the trial.

        :param challengers: Flat parameters of the challengers, ``(n, n_params)``
        :param max_steps: Steps the held-out episodes may take (None: no limit)
        :param collect_transitions: Whether the held-out rollouts keep their transitions
        :param allowance: Held-out steps the whole duel may take for its longer trial (None: no round beyond
            ``champion_eval_episodes``)
        :return: The held-out rollouts played, and the trial episodes each row played whole: 0 when the trial decided
            nothing (cut by the budget, or not fitting it)
        """
        champion = self.champion_state
        rows = champion.trial_rows(challengers)
        trial = self._held_out_rollout(rows, max_steps, collect_transitions)
        if trial is None or trial.n_cut:
            return ([] if trial is None else [trial]), 0
        played = [trial]
        returns = np.asarray(trial.returns, dtype=np.float64)
        if allowance is not None:
            rounds = self._extra_trial_rounds(rows, trial, allowance, max_steps, collect_transitions)
            played += rounds
            whole = [np.asarray(r.returns, dtype=np.float64) for r in rounds if not r.n_cut]
            returns = np.concatenate([returns, *whole], axis=1)
        winner = champion.challenge(len(challengers), returns, returns.mean(axis=1))
        n_episodes = returns.shape[1]
        if winner is None:
            return played, n_episodes
        params = challengers[winner]
        left = None if max_steps is None else max_steps - sum(r.n_steps for r in played)
        confirmation = self._held_out_rollout(params[None], left, collect_transitions)
        if confirmation is None:
            return played, n_episodes
        if not confirmation.n_cut:
            champion.crown(params, th.as_tensor(confirmation.returns[0], dtype=th.float64), self.generation)
        return [*played, confirmation], n_episodes

    def _extra_trial_rounds(
        self,
        rows: th.Tensor,
        trial: PopulationRollout,
        allowance: int,
        max_steps: int | None,
        collect_transitions: bool,
    ) -> list[PopulationRollout]:
        """
        :param rows: The trial's rows (:meth:`~sb3_xddpg.common.champion.Champion.trial_rows`)
        :param trial: Their first ``champion_eval_episodes`` episodes, played whole
        :param allowance: Held-out steps the duel may take, the trial's included
        :param max_steps: Steps its held-out episodes may take (None: no limit)
        :param collect_transitions: Whether the rollouts keep their transitions
        :return: The rounds of one more episode per row, each on fresh held-out seeds; only the last may have been
            cut by the budget (it then decides nothing)
        """
        longest = int(np.max(trial.lengths))
        confirmation = self.champion_eval_episodes * max(longest, int(self._episode_length_estimate() or 0))
        spent = trial.n_steps
        rounds: list[PopulationRollout] = []
        while True:
            room = allowance - confirmation - spent
            if max_steps is not None:
                room = min(room, max_steps - confirmation - spent)
            if room < len(rows) * longest:
                return rounds
            played = self._held_out_rollout(rows, room, collect_transitions, n_episodes=1)
            assert played is not None  # room holds an episode per row
            spent += played.n_steps
            rounds.append(played)
            if played.n_cut:
                return rounds
            longest = max(longest, int(np.max(played.lengths)))

    def _held_out_rollout(
        self, params: th.Tensor, max_steps: int | None, collect_transitions: bool, n_episodes: int | None = None
    ) -> PopulationRollout | None:
        """
        :param params: Rows to evaluate, ``(n, n_params)``
        :param max_steps: Steps the episodes may take (None: no limit)
        :param collect_transitions: Whether to keep the transitions
        :param n_episodes: Held-out episodes per row (None: ``champion_eval_episodes``)
        :return: ``n_episodes`` held-out episodes of each row, None if they cannot fit ``max_steps`` (not played)
        """
        per_row = self.champion_eval_episodes if n_episodes is None else n_episodes
        total = len(params) * per_row
        if max_steps is not None and max_steps < total:
            return None
        seeds = self._rng().integers(*HELD_OUT_SEEDS, size=(len(params), per_row))
        limit = episode_limit(max_steps, total)
        normalizer = ObservationNormalizer.from_model(self)
        return self.population_evaluator.evaluate(params, seeds, normalizer, collect_transitions, limit)

    @property
    def champion(self) -> Actor:
        """
        The individual a user deploys, as a new SB3 actor (``predict``, ``save``, usable with
        ``evaluate_policy``): chosen on held-out episodes, with ``champion_fitness`` the mean of
        ``champion_returns``, held-out episodes played after it was chosen (see :meth:`challenge_champion`;
        with ``champion_eval_episodes=0``: the highest scalar fitness ever seen).

        :raises ValueError: before a champion is crowned, saying why none is (:meth:`no_champion_reason`)
        """
        if not self.champion_state.crowned:
            raise ValueError(f"{type(self).__name__} has no champion: {self.no_champion_reason()}")
        return self.individual(self.champion_state.params)

    def no_champion_reason(self) -> str:
        """
        :return: Why no champion has been crowned yet, read from the model's state (the last generation this
            process ran or folded in), and the budget that would have held one
        """
        last = self.last_generation
        if self._total_timesteps == 0:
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

    def _first_generation_budget(self) -> str:
        """:return: What budget a first generation needs, as the end of :meth:`no_champion_reason`'s sentence"""
        cost = self.expected_generation_cost()
        if cost is None:
            return ": the cost of a generation is unknown (the env's episodes have no TimeLimit)"
        return f": a generation with its held-out episodes costs about {cost} env steps"

    def _next_generation_budget(self) -> str:
        """:return: The budget one more whole generation needs, as the end of :meth:`no_champion_reason`'s sentence"""
        cost = self.expected_generation_cost()
        return "" if cost is None else f" (a budget of about {self.num_timesteps + cost} env steps would hold one more)"

    def _warn_if_no_champion(self, deployed: str) -> None:
        """
        The end of ``learn``: warn when no champion has been crowned, saying why and what ``model.champion`` is then.

        :param deployed: What ``model.champion`` gives meanwhile, for the warning
        """
        if not self.champion_state.crowned:
            warnings.warn(
                f"{type(self).__name__}.learn() crowned no champion: {self.no_champion_reason()}. {deployed}", stacklevel=3
            )

    # What champion_state holds, under the names these had before it (read-only: the champion changes through its
    # methods). SB3's load also puts the tensors of zips saved before champion_state back through them.

    @property
    def champion_params(self) -> th.Tensor:
        """The champion's flat parameters (``champion_state.params``)."""
        return self.champion_state.params

    @property
    def champion_fitness(self) -> th.Tensor:
        """The mean of ``champion_returns`` (``champion_state.fitness``), ``-inf`` before a champion is crowned."""
        return self.champion_state.fitness

    @property
    def champion_returns(self) -> th.Tensor:
        """The held-out returns ``champion_fitness`` is the mean of (``champion_state.returns``)."""
        return self.champion_state.returns

    @property
    def champion_trial_returns(self) -> th.Tensor:
        """The champion's pooled held-out trial returns (``champion_state.trial_returns``)."""
        return self.champion_state.trial_returns

    @property
    def champion_generation(self) -> int:
        """The generation the champion was crowned in, -1 before any (``champion_state.generation``)."""
        return self.champion_state.generation

    def individual(self, params: th.Tensor) -> Actor:
        """
        :param params: Flat parameters, e.g. a row of ``population``
        :return: A new SB3 actor with these parameters, on the algorithm's device
        """
        actor = self.new_actor().to(self.device)
        vector_to_actor(params, actor)
        return actor.eval()
