""":class:`EvolutionaryAlgorithm`, what GA and XTD3 share: an SB3 algorithm holding a genetic search and a step budget."""

from collections.abc import Callable
from typing import Any, Protocol, cast

import cloudpickle
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, ProgressBarCallback
from stable_baselines3.td3.policies import Actor

from sb3_xddpg.common.budget import StepBudget, episode_step_limit
from sb3_xddpg.common.callbacks import all_callbacks, find_progress_bar
from sb3_xddpg.common.champion import SAVED_TENSORS as CHAMPION_TENSORS
from sb3_xddpg.common.checks import GASettings, check_total_timesteps
from sb3_xddpg.common.evaluation import (
    ObservationNormalizer,
    PopulationEvaluator,
    PopulationRollout,
    check_evaluator_args,
    make_evaluator,
)
from sb3_xddpg.common.evaluation.envs import EnvFactory, check_no_running_statistics, checked_population_env_factory
from sb3_xddpg.common.loading import check_loaded_population, restore_champion_generation, upgrade_saved_attributes
from sb3_xddpg.common.notices import warn
from sb3_xddpg.common.results import FinalChallenge, GenerationResult, record_final_challenge, record_generation
from sb3_xddpg.common.search import BootstrapValue, GeneticSearch
from sb3_xddpg.common.views import SearchViews

# The search's tensors as SB3 saves them (``_get_torch_save_params``), through the model's views of them.
POPULATION_VARIABLES = ["population", "population_fitness", *CHAMPION_TENSORS]


def checked_ga_settings(args: dict[str, Any]) -> GASettings:
    """
    :param args: The GA's arguments by name (a constructor's ``locals()``, or ``vars(model)``)
    :return: Them, checked as construction checks them, the evaluator's included
    :raises ValueError: naming the offending parameter and the allowed range
    """
    settings = GASettings.from_args(args)
    check_evaluator_args(settings.evaluator, settings.n_eval_workers, settings.eval_timeout)
    return settings


class ActorMaker(Protocol):
    """A policy that makes actors of the population's architecture (SB3's ``TD3Policy``, :class:`~sb3_xddpg.ga.GAPolicy`)."""

    def make_actor(self) -> Actor: ...


class EvolutionaryAlgorithm(SearchViews, BaseAlgorithm):
    """
    An SB3 algorithm that holds a genetic search (``model.search``) and a step budget (``model.budget``): the base of
    GA and XTD3.
    """

    search: GeneticSearch
    budget: StepBudget
    # What follows num_timesteps in one learn (_count_steps): its progress bar and callbacks; not saved.
    _progress_bar: ProgressBarCallback | None = None
    _followers: tuple[BaseCallback, ...] = ()

    def _store_ga_args(self, args: dict[str, Any]) -> None:
        """Check the GA's arguments of the constructor's ``locals()`` and store them under their own names."""
        settings = checked_ga_settings(args)
        self.population_size = settings.population_size
        self.n_eval_episodes = settings.n_eval_episodes
        self.elite_fraction = settings.elite_fraction
        self.tournament_size = settings.tournament_size
        self.crossover_prob = settings.crossover_prob
        self.mutation_sigma = settings.mutation_sigma
        self.mutation_rate = settings.mutation_rate
        self.n_champion_candidates = settings.n_champion_candidates
        self.champion_eval_episodes = settings.champion_eval_episodes
        self.champion_budget = settings.champion_budget
        self.common_random_numbers = settings.common_random_numbers
        self.population_env = settings.population_env
        self.evaluator = settings.evaluator
        self.n_eval_workers = settings.n_eval_workers
        self.eval_timeout = settings.eval_timeout

    def _setup_search(self, learner_challenges: bool) -> None:
        """Build the search and the budget (or restore ``load``'s); ``learner_challenges``: in the final challenge."""
        settings = self._checked_ga_settings()
        n_final_challengers = settings.n_champion_candidates + int(learner_challenges)
        if self.env is not None:
            self._population_env_factory()  # fail here, not at the first generation
        champion_generation = upgrade_saved_attributes(vars(self))
        template = cast(ActorMaker, self.policy).make_actor()  # drawn, as the initial population's stream has been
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
        restore_champion_generation(search, champion_generation)
        self.search, self.budget = search, budget

    def _evaluator_is_async(self) -> bool:
        """:return: Whether the population's evaluator runs asynchronous generations (X-DDPG's ``async_generations``)"""
        return False

    def _checked_ga_settings(self) -> GASettings:
        """:return: The GA's arguments as the model holds them, checked (:func:`checked_ga_settings`)"""
        return checked_ga_settings(vars(self))

    def _check_settings(self) -> GASettings:
        """:return: The GA's settings, checked as the model holds them (every ``learn`` and ``save``; subclasses add theirs)"""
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
        """At every ``learn``: the search and the budget take the settings as the model holds them."""
        settings = self._check_settings()
        search, budget = self.search, self.budget
        if settings != search.settings:
            search.close_evaluator()
            learner = budget.n_final_challengers - search.settings.n_champion_candidates  # XDDPG's learner's actor
            search.settings = settings
            budget.setup(settings, search.champion, settings.n_champion_candidates + learner, episode_step_limit(self.env))

    def _start_learn(self, total_timesteps: Any) -> int:
        """:return: ``total_timesteps`` as an int, checked (:func:`check_total_timesteps`), the settings applied"""
        total_timesteps = check_total_timesteps(total_timesteps)
        self._apply_settings()
        self._learn_called = True
        return total_timesteps

    def save(self, path: Any, exclude: Any = None, include: Any = None) -> None:
        """
        SB3's ``save``, after :meth:`_check_settings` (a file ``save`` writes loads).

        :param path: Where to save (a path, or a file object)
        :param exclude: Names of parameters to leave out, on top of the default ones (see SB3)
        :param include: Names of parameters that would be left out by default, to save anyway (see SB3)
        :raises ValueError: see :meth:`_check_settings`
        """
        self._check_settings()
        super().save(path, exclude, include)

    def new_actor(self) -> Actor:
        """:return: A new actor of the architecture every individual has (both SB3's TD3Policy and GAPolicy make one),
        for parameters to be copied into: built without drawing from torch's global generator, so that when one is
        built (an evaluator's, at its first generation after ``load``) does not change the run's random numbers"""
        with th.random.fork_rng(devices=[]):
            return cast(ActorMaker, self.policy).make_actor()  # SB3 types the policy as a BasePolicy

    def _population_env_factory(self) -> EnvFactory:
        """:return: How to make the population's envs (:func:`~.checked_population_env_factory`)"""
        return checked_population_env_factory(self.population_env, self.env, self.observation_space, self.action_space)

    def _start_budget(self, callback: BaseCallback, reset_num_timesteps: bool, envs_reset: bool) -> None:
        """:meth:`StepBudget.start_learn`; this ``learn``'s progress bar and callbacks follow ``num_timesteps``."""
        self.budget.start_learn(reset_num_timesteps, self.n_envs, envs_reset)
        self._progress_bar = find_progress_bar(callback)
        self._followers = tuple(all_callbacks(callback))

    def _count_steps(self, steps: int) -> None:
        """Count the budget's ``steps`` in ``num_timesteps``; the progress bar and the callbacks follow."""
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
        horizon: int | None = None,
        value: BootstrapValue | None = None,
    ) -> GenerationResult:
        """
        One generation (:class:`~sb3_xddpg.common.search.GeneticSearch`): evaluated, the champion challenged, reproduced.

        :param injected: Flat parameters of an actor to inject in the last row (the learner's in X-DDPG), or None
        :param collect_transitions: Whether the result should hold the evaluation transitions
        :param max_steps: Environment steps the generation may take at most (None: no limit); episodes are truncated to it
        :param n_candidates: Children made per offspring row, of which ``score`` keeps the best (1: all are kept)
        :param score: The surrogate fitness of children, with ``n_candidates`` above 1
        :param horizon: Steps after which the evaluation's episodes are cut (None: whole episodes)
        :param value: Values the states they were cut at (X-DDPG's ``fitness_horizon``: the learner's critic)
        :return: What happened; also kept as ``last_generation``
        """
        injected_index, seeds = self.search.start_generation(injected)
        rollout = self.search.evaluate(seeds, collect_transitions, max_steps, horizon)
        return self.finish_generation(
            rollout, injected_index, max_steps=max_steps, collect_transitions=collect_transitions,
            n_candidates=n_candidates, score=score, value=value,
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
        value: BootstrapValue | None = None,
    ) -> GenerationResult:
        """
        :meth:`~sb3_xddpg.common.search.GeneticSearch.finish_generation`, its steps counted, and its log (the ``ga/`` keys).

        :param rollout: The evaluation of ``population``
        :param injected_index: What ``search.start_generation`` returned
        :param gradient_steps_during_evaluation: Gradient steps the learner took during the evaluation
        :param max_steps: The generation's step budget (None: no limit)
        :param collect_transitions: Whether the held-out episodes' transitions are kept too
        :param n_candidates: Children made per offspring row, of which ``score`` keeps the best (1: all are kept)
        :param score: The surrogate fitness of children, with ``n_candidates`` above 1
        :param value: Values the episodes the evaluation's horizon cut (None: their returns)
        :return: What happened
        """
        result = self.search.finish_generation(
            rollout, injected_index, gradient_steps_during_evaluation, max_steps, collect_transitions,
            n_candidates, score, num_timesteps=self.num_timesteps, total_timesteps=self._total_timesteps, value=value,
        )  # fmt: skip
        self._count_steps(self.budget.count_generation(result))
        record_generation(self.logger, result, self.search.champion, self.search.champion_origin, self.budget.eval_timesteps)
        return result

    def play_final_challenge(self, total_timesteps: int) -> FinalChallenge:
        """
        :param total_timesteps: The budget ``learn`` works to
        :return: The final challenge with the population's elites (:meth:`_final_challenge`)
        """
        return self._final_challenge(total_timesteps, collect_transitions=False)

    def _final_challenge(
        self, total_timesteps: int, collect_transitions: bool, agent: th.Tensor | None = None
    ) -> FinalChallenge:
        """:return: The final challenge played (``agent``: the learner's actor, None for a GA), counted and logged"""
        result = self.search.play_final_challenge(total_timesteps, self.num_timesteps, collect_transitions, agent)
        self._count_steps(self.budget.count_final_challenge(result))
        record_final_challenge(self.logger, result, self.search.champion)
        return result

    # The champion.

    @property
    def champion(self) -> Actor:
        """
        The individual a user deploys, as a new SB3 actor, chosen on held-out episodes (the user guide's "The champion").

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

    def _finish_learn(self, deployed: str) -> None:
        """End a ``learn``: release the evaluator; warn of no champion (``deployed``) or an undecided final challenge."""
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
        SB3's ``set_env``; the population's envs and the budget's ``TimeLimit`` follow the new env.

        :param env: The new environment, with the model's spaces
        :param force_reset: Whether to reset the env before the next ``learn`` (see SB3)
        :raises ValueError: if it keeps running statistics across episodes; the model keeps its env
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
        SB3's ``load`` (refusing a file of another kind of model), then a check of the saved population's shapes.

        :raises ValueError: if the file holds another kind of model, or the saved population or champion has the wrong shape
        """
        model = super().load(path, env, device, custom_objects, print_system_info, force_reset, **kwargs)
        check_loaded_population(model.search, path)
        return model

    def close_population_evaluator(self) -> None:
        """Release the evaluation environments and workers (a later generation builds them again)."""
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
