"""
:class:`EvolutionaryAlgorithm`: what GA and XTD3 (so XDDPG) share as SB3 algorithms that hold a genetic search
(``model.search``, :class:`~sb3_xddpg.common.search.GeneticSearch`) and a step budget (``model.budget``,
:class:`~sb3_xddpg.common.budget.StepBudget`): building them in ``_setup_model``, the model's read-only views of
their state, a generation's log, the save hooks, ``load``'s check of the population and ``set_env``.
"""

from collections.abc import Callable
from typing import Any, Protocol, cast

import cloudpickle
import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, ProgressBarCallback
from stable_baselines3.td3.policies import Actor

from sb3_xddpg.common.budget import StepBudget, episode_step_limit
from sb3_xddpg.common.callbacks import all_callbacks, find_progress_bar
from sb3_xddpg.common.champion import SAVED_TENSORS as CHAMPION_TENSORS
from sb3_xddpg.common.champion import Champion
from sb3_xddpg.common.checks import GASettings, check_total_timesteps
from sb3_xddpg.common.evaluation import (
    ObservationNormalizer,
    PopulationEvaluator,
    PopulationRollout,
    check_evaluator_args,
    make_evaluator,
)
from sb3_xddpg.common.evaluation.envs import EnvFactory, check_no_running_statistics, checked_population_env_factory
from sb3_xddpg.common.loading import check_loaded_population, upgrade_saved_attributes
from sb3_xddpg.common.notices import warn
from sb3_xddpg.common.results import FinalChallenge, GenerationResult, record_final_challenge, record_generation
from sb3_xddpg.common.search import GeneticSearch

# The search's tensors as SB3 saves them (``_get_torch_save_params``; loadable with weights_only=True), through the
# model's views of them.
POPULATION_VARIABLES = ["population", "population_fitness", *CHAMPION_TENSORS]


class ActorMaker(Protocol):
    """A policy that makes actors of the population's architecture (SB3's ``TD3Policy``, :class:`~sb3_xddpg.ga.GAPolicy`)."""

    def make_actor(self) -> Actor: ...


class EvolutionaryAlgorithm(BaseAlgorithm):
    """
    An SB3 algorithm that holds a genetic search and a step budget: the base of ``GA(EvolutionaryAlgorithm)`` and
    ``XTD3(EvolutionaryAlgorithm, AETD3)``. Its constructor stores the GA's arguments under their own names (SB3's
    ``load`` and rl-zoo3 read them there); ``_setup_model`` calls :meth:`_setup_search`, which builds the search and
    the budget from them, or restores those ``load`` found in the file.

    The model's views of the search's state (read-only but ``population``, which may be set to a tensor of its shape:
    they change through the search): ``population``,
    ``population_fitness``, ``champion_state`` (and its ``champion_params``, ``champion_returns``,
    ``champion_trial_returns``, ``champion_fitness``, ``champion_generation``), ``generation``, ``ga_rng``,
    ``last_generation``, ``final_challenge``, ``population_evaluator``; of the budget's: ``eval_timesteps``,
    ``held_out_timesteps``, ``explorer_timesteps``.
    """

    search: GeneticSearch
    budget: StepBudget
    # Whether learn() has been called on the model (a file saved before it was kept: whether its budget was set).
    _learn_called: bool = False
    # The GA's arguments (GASettings) are attributes under their own names; this one is read as the model holds it.
    population_env: Any
    # What follows num_timesteps in one learn (_count_steps): its progress bar and callbacks; not saved.
    _progress_bar: ProgressBarCallback | None = None
    _followers: tuple[BaseCallback, ...] = ()

    def _store_ga_args(self, args: dict[str, Any]) -> None:
        """
        :param args: The constructor's arguments by name (its ``locals()``); the GA's are checked and stored
        :raises ValueError: naming the offending parameter and the allowed range
        """
        settings = GASettings.from_args(args)
        check_evaluator_args(settings.evaluator, settings.n_eval_workers, settings.eval_timeout)
        vars(self).update(vars(settings))

    def _setup_search(self, learner_challenges: bool) -> None:
        """
        Build the search and the budget (``load`` then puts the saved tensors in place), or restore those ``load``
        found in the file, from the GA's arguments as the model holds them (checked again: ``load`` may change them).

        :param learner_challenges: Whether the learner's actor challenges the champion in the final challenge, beside
            the ``n_champion_candidates`` fittest elites
        """
        settings = self._checked_ga_settings()
        n_final_challengers = settings.n_champion_candidates + int(learner_challenges)
        if self.env is not None:
            self._population_env_factory()  # fail here, not at the first generation
        champion_generation = upgrade_saved_attributes(vars(self))
        template = self.new_actor()
        search = vars(self).get("search") or GeneticSearch(self.seed)
        budget = vars(self).get("budget") or StepBudget()

        def evaluator() -> PopulationEvaluator:
            env_fn = self._population_env_factory()
            current = search.settings  # the settings of the moment (see _apply_settings)
            return make_evaluator(
                current.evaluator,
                env_fn,
                self.new_actor(),
                current.n_eval_workers,
                current.eval_timeout,
                async_generations=self._evaluator_is_async(),
            )

        search.setup(settings, template, budget, evaluator, lambda: ObservationNormalizer.from_model(self), self.new_actor)
        budget.setup(settings, search.champion, n_final_challengers, episode_step_limit(self.env))
        if champion_generation is not None:
            search.champion.restore_generation(champion_generation)
        self.search, self.budget = search, budget

    def _evaluator_is_async(self) -> bool:
        """:return: Whether the population's evaluator runs asynchronous generations (X-DDPG's ``async_generations``)"""
        return False

    def _checked_ga_settings(self) -> GASettings:
        """
        :return: The GA's arguments as the model holds them, checked as the constructor checks them
        :raises ValueError: naming the offending parameter and what is allowed
        """
        settings = GASettings.from_args(vars(self))
        check_evaluator_args(settings.evaluator, settings.n_eval_workers, settings.eval_timeout)
        return settings

    def _check_settings(self) -> GASettings:
        """
        Check the settings as the model holds them now, as construction and ``load`` check them: at the start of every
        ``learn`` and at ``save`` (a file that ``save`` writes loads), so that a setting changed after construction is
        refused by name where it would be used. Subclasses add their own settings.

        :return: The GA's settings
        :raises ValueError: naming the offending parameter and what is allowed; ``population_size`` cannot change once
            the population is made (its rows are the individuals); a changed ``population_env`` is checked as
            construction checks it
        """
        settings = self._checked_ga_settings()
        rows = len(self.search.population)
        if settings.population_size != rows:
            raise ValueError(
                f"population_size is {settings.population_size}, but this model's population has {rows} rows: it is "
                f"fixed once the population is made. Set it back to {rows}, or make a new model with population_size="
                f"{settings.population_size} (and seed it with model.population = ...)"
            )
        if settings.population_env is not self.search.settings.population_env and self.env is not None:
            self._population_env_factory()  # as construction checks it, not at the first generation
        return settings

    def _apply_settings(self) -> None:
        """
        The start of every ``learn``: :meth:`_check_settings`, then the search and the budget use the GA's settings as
        the model holds them, as after ``load`` (which builds them from the same attributes); an evaluator left open
        whose settings changed is closed, to be built again with them at the next generation.

        :raises ValueError: see :meth:`_check_settings`
        """
        settings = self._check_settings()
        search, budget = self.search, self.budget
        if settings != search.settings:
            search.close_evaluator()
            learner = budget.n_final_challengers - search.settings.n_champion_candidates  # XDDPG's learner's actor
            search.settings = settings
            budget.setup(settings, search.champion, settings.n_champion_candidates + learner, episode_step_limit(self.env))

    def _start_learn(self, total_timesteps: Any) -> int:
        """
        What every ``learn`` does first, before it trains: ``total_timesteps`` checked (:func:`check_total_timesteps`)
        and the settings applied (:meth:`_apply_settings`).

        :param total_timesteps: What ``learn`` was given
        :return: It as an int
        :raises ValueError: naming ``total_timesteps``, or the setting that is refused
        """
        total_timesteps = check_total_timesteps(total_timesteps)
        self._apply_settings()
        self._learn_called = True
        return total_timesteps

    def save(self, path: Any, exclude: Any = None, include: Any = None) -> None:
        """
        SB3's ``save``, after :meth:`_check_settings`, so that a setting changed after construction to a value ``load``
        would refuse is refused here, by name, and the file written loads.

        :param path: Where to save (a path, or a file object)
        :param exclude: Names of parameters to leave out, on top of the default ones (see SB3)
        :param include: Names of parameters that would be left out by default, to save anyway (see SB3)
        :raises ValueError: see :meth:`_check_settings`
        """
        self._check_settings()
        super().save(path, exclude, include)

    def new_actor(self) -> Actor:
        """:return: A new actor of the architecture every individual has (both SB3's TD3Policy and GAPolicy make one)."""
        policy = cast(ActorMaker, self.policy)  # SB3 types it as a BasePolicy
        return policy.make_actor()

    def _population_env_factory(self) -> EnvFactory:
        """
        :return: How to make the population's envs: ``population_env`` (None: copies of the training env) seen
            through the training env's observation wrappers (see :mod:`sb3_xddpg.common.evaluation.envs`)
        :raises ValueError: if they cannot be made, their spaces differ from the model's, or they or the training
            env keep running statistics across episodes (see
            :func:`~sb3_xddpg.common.evaluation.envs.checked_population_env_factory`)
        """
        return checked_population_env_factory(self.population_env, self.env, self.observation_space, self.action_space)

    def _start_budget(self, callback: BaseCallback, reset_num_timesteps: bool, envs_reset: bool) -> None:
        """
        :meth:`StepBudget.start_learn` in ``_setup_learn``; this ``learn``'s progress bar and callbacks follow
        ``num_timesteps`` (:meth:`_count_steps`).

        :param callback: The callbacks of this ``learn``
        :param reset_num_timesteps: Whether ``learn`` resets ``num_timesteps``
        :param envs_reset: Whether SB3 resets the envs
        """
        self.budget.start_learn(reset_num_timesteps, self.n_envs, envs_reset)
        self._progress_bar = find_progress_bar(callback)
        self._followers = tuple(all_callbacks(callback))

    def _count_steps(self, steps: int) -> None:
        """
        Count evaluation steps in ``num_timesteps``, the one place that does beside SB3's explorer steps; the
        progress bar and every callback's ``num_timesteps`` follow at once.

        :param steps: What the budget returned (:meth:`StepBudget.count`)
        """
        self.num_timesteps += steps
        self._show_progress()
        for callback in self._followers:
            callback.num_timesteps = self.num_timesteps

    def _show_progress(self) -> None:
        """Set the progress bar to the steps of this ``learn``, whatever SB3's ``ProgressBarCallback`` added."""
        bar = self._progress_bar
        if bar is not None:
            bar.pbar.update(self.num_timesteps - self._num_timesteps_at_start - bar.pbar.n)

    # A generation, counted and logged.

    def run_generation(
        self,
        injected: th.Tensor | None = None,
        collect_transitions: bool = False,
        max_steps: int | None = None,
        n_candidates: int = 1,
        score: Callable[[th.Tensor], th.Tensor] | None = None,
    ) -> GenerationResult:
        """
        One generation (:class:`~sb3_xddpg.common.search.GeneticSearch`): ``injected`` (if given) replaces the last
        row of the population; every individual plays ``n_eval_episodes`` episodes without noise and its scalar
        fitness is the mean return; the champion is challenged, then elites survive unchanged and the rest is
        replaced by offspring. Every evaluation step, held-out episodes included, counts in ``num_timesteps``.

        :param injected: Flat parameters of an actor to inject (the learner's in X-DDPG), or None
        :param collect_transitions: Whether the result should hold the evaluation transitions
        :param max_steps: Environment steps the generation may take at most (None: no limit); episodes are
            truncated to fit it (see :meth:`~sb3_xddpg.common.budget.StepBudget.generation_can_start`)
        :param n_candidates: Children made per offspring row, of which ``score`` keeps the best (1: all are kept)
        :param score: The surrogate fitness of children, with ``n_candidates`` above 1
        :return: What happened; also kept as ``last_generation``
        """
        injected_index, seeds = self.search.start_generation(injected)
        rollout = self.search.evaluate(seeds, collect_transitions, max_steps)
        return self.finish_generation(
            rollout, injected_index, max_steps=max_steps, collect_transitions=collect_transitions,
            n_candidates=n_candidates, score=score,
        )  # fmt: skip

    def finish_generation(
        self,
        rollout: PopulationRollout,
        injected_index: int | None,
        gradient_steps_during_evaluation: int = 0,
        max_steps: int | None = None,
        collect_transitions: bool = False,
        n_candidates: int = 1,
        score: Callable[[th.Tensor], th.Tensor] | None = None,
    ) -> GenerationResult:
        """
        :meth:`~sb3_xddpg.common.search.GeneticSearch.finish_generation`, then the generation's log (the ``ga/`` keys).

        :param rollout: The evaluation of ``population``
        :param injected_index: What ``search.start_generation`` returned
        :param gradient_steps_during_evaluation: Gradient steps the learner took during the evaluation
        :param max_steps: The generation's step budget (None: no limit)
        :param collect_transitions: Whether the held-out episodes' transitions are kept too
        :param n_candidates: Children made per offspring row, of which ``score`` keeps the best (1: all are kept)
        :param score: The surrogate fitness of children, with ``n_candidates`` above 1
        :return: What happened
        """
        result = self.search.finish_generation(
            rollout, injected_index, gradient_steps_during_evaluation, max_steps, collect_transitions,
            n_candidates, score, num_timesteps=self.num_timesteps, total_timesteps=self._total_timesteps,
        )  # fmt: skip
        self._count_steps(self.budget.count_generation(result))
        record_generation(self.logger, result, self.search.champion, self.search.champion_origin, self.budget.eval_timesteps)
        return result

    def play_final_challenge(self, total_timesteps: int) -> FinalChallenge:
        """
        :meth:`~sb3_xddpg.common.search.GeneticSearch.play_final_challenge` with the population's elites, and its log.

        :param total_timesteps: The budget ``learn`` works to
        :return: What happened
        """
        return self._final_challenge(total_timesteps, collect_transitions=False)

    def _final_challenge(
        self, total_timesteps: int, collect_transitions: bool, agent: th.Tensor | None = None
    ) -> FinalChallenge:
        """
        :param total_timesteps: The budget ``learn`` works to
        :param collect_transitions: Whether the held-out rollouts keep their transitions
        :param agent: The learner's actor's flat parameters (None: a GA's, none)
        :return: The final challenge played, counted and logged
        """
        result = self.search.play_final_challenge(total_timesteps, self.num_timesteps, collect_transitions, agent)
        self._count_steps(self.budget.count_final_challenge(result))
        record_final_challenge(self.logger, result, self.search.champion)
        return result

    # The champion.

    @property
    def champion(self) -> Actor:
        """
        The individual a user deploys, as a new SB3 actor (``predict``, ``save``, usable with
        ``evaluate_policy``): chosen on held-out episodes, with ``champion_fitness`` the mean of
        ``champion_returns``, held-out episodes played after it was chosen (see
        :meth:`~sb3_xddpg.common.search.GeneticSearch.challenge_champion`; with ``champion_eval_episodes=0``: the
        highest scalar fitness ever seen).

        :raises ValueError: before a champion is crowned, saying why none is (:meth:`no_champion_reason`)
        """
        if not self.search.champion.crowned:
            raise ValueError(f"{type(self).__name__} has no champion: {self.no_champion_reason()}")
        return self.individual(self.search.champion.params)

    def individual(self, params: th.Tensor) -> Actor:
        """
        :param params: Flat parameters, e.g. a row of ``population``
        :return: A new SB3 actor with these parameters, on the algorithm's device
        """
        return self.search.individual(params, self.device)

    def no_champion_reason(self) -> str:
        """
        :return: Why no champion has been crowned yet, read from the model's state (the last generation this
            process ran or folded in), and the budget that would have held one
        """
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
    def learn_called(self) -> bool:
        """Whether ``learn`` has been called on the model (``learn(0)`` included), here or before it was saved."""
        return self._learn_called or self._total_timesteps > 0

    def _first_generation_budget(self) -> str:
        """:return: What budget a first generation needs, as the end of :meth:`no_champion_reason`'s sentence"""
        cost = self.budget.expected_generation_cost()
        if cost is None:
            return ": the cost of a generation is unknown (the env's episodes have no TimeLimit)"
        return f": a generation with its held-out episodes costs about {cost} env steps"

    def _next_generation_budget(self) -> str:
        """:return: The budget one more whole generation needs, as the end of :meth:`no_champion_reason`'s sentence"""
        cost = self.budget.expected_generation_cost()
        return "" if cost is None else f" (a budget of about {self.num_timesteps + cost} env steps would hold one more)"

    def _finish_learn(self, deployed: str) -> None:
        """
        The end of a ``learn`` that returns: release the population's workers and environments (the next generation
        starts them again, so that an idle model holds no Ray CPU another model's workers wait for), and warn when no
        champion has been crowned, saying why and what ``model.champion`` is then, or when the final challenge did
        not decide between the champion and its challengers.

        :param deployed: What ``model.champion`` gives meanwhile, for the warning
        """
        self.close_population_evaluator()
        champion = self.search.champion
        if not champion.crowned:
            warn(f"{type(self).__name__}.learn() crowned no champion: {self.no_champion_reason()}. {deployed}")
        elif self.search.settings.champion_eval_episodes > 0 and self._total_timesteps > 0:
            final, budget, share = self.budget.final_challenge, self.budget, self.search.settings.champion_budget
            cut = final is not None and final.held_out and final.trial_episodes == 0
            if cut or (final is None and budget.final_challenge_shape(self._total_timesteps) == (0, 0)):
                why = "its trial was cut by the budget" if cut else "no trial fits"
                warn(
                    f"{type(self).__name__}.learn()'s final challenge decided nothing ({why}: {budget.held_out_timesteps} "
                    f"held-out steps of champion_budget={share} of {self._total_timesteps} spent, a trial takes 4 episodes "
                    f"of up to {budget.episode_length_estimate()} steps): model.champion is generation "
                    f"{champion.generation}'s champion (fitness {float(champion.fitness):.2f})"
                )

    # SB3's methods.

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
        budget = self.budget
        budget.setup(budget.settings, budget.champion, budget.n_final_challengers, episode_step_limit(self.env))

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
        check_loaded_population(model.search, path)
        return model

    def close_population_evaluator(self) -> None:
        """
        Release the evaluation environments and workers (a later generation builds them again). ``learn`` does it
        when it returns; a ``learn`` that raised (Ctrl-C) keeps them, with X-TD3's evaluation in flight, which this
        drops.
        """
        self.search.close_evaluator()

    def _excluded_save_params(self) -> list[str]:
        unpicklable = []
        if self.population_env is not None and not isinstance(self.population_env, str):
            try:
                cloudpickle.dumps(self.population_env)
            except Exception as error:
                warn(
                    f"population_env={self.population_env!r} cannot be pickled ({type(error).__name__}: {error}): it is "
                    f"left out of the saved model, which loads with copies of its env for the population unless you "
                    f"pass it again: {type(self).__name__}.load(path, population_env=...)"
                )
                unpicklable.append("population_env")
        return [*unpicklable, "_progress_bar", "_followers", *super()._excluded_save_params()]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, variables = super()._get_torch_save_params()
        return state_dicts, [*variables, *POPULATION_VARIABLES]

    # Read-only views of the search's and the budget's state.

    @property
    def population(self) -> th.Tensor:
        """The population, ``(population_size, n_params)``, a row per individual in ``actor.parameters()`` order."""
        return self.search.population

    @population.setter
    def population(self, population: th.Tensor) -> None:
        """
        Set the population (to seed it, say) to a copy of ``population`` (:meth:`~sb3_xddpg.common.search.GeneticSearch.
        set_population`): its fitness is unknown (NaN) until a generation evaluates it, and its origins ``unknown``.

        :param population: A float32 tensor of the shape the population has, of finite values (see
            :func:`~sb3_xddpg.common.search.check_population`)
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
