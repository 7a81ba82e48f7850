import inspect
from collections.abc import Sequence
from typing import Any, TypeVar, cast

import numpy as np
import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule, TrainFreq, TrainFrequencyUnit
from stable_baselines3.td3.policies import Actor, TD3Policy

from sb3_xddpg.aetd3 import AETD3
from sb3_xddpg.common.callbacks import GenerationCallback, as_callback
from sb3_xddpg.common.checks import MUTATION_SIGMA, GASettings, check_xtd3_args
from sb3_xddpg.common.docstrings import with_ga_parameters
from sb3_xddpg.common.evaluation import EnvFactory, Transitions
from sb3_xddpg.common.evolution import EvolutionaryAlgorithm
from sb3_xddpg.common.population import actor_to_vector
from sb3_xddpg.common.results import FinalChallenge, GenerationResult
from sb3_xddpg.xtd3.allocation import next_allocation
from sb3_xddpg.xtd3.bridges import BridgeSettings, LearnerBridge, non_finite_networks
from sb3_xddpg.xtd3.pending import PendingGeneration

SelfXTD3 = TypeVar("SelfXTD3", bound="XTD3")

#: The arguments XTD3 passes on to its learner's constructor (AETD3's, but the last, ``_init_setup_model``).
LEARNER_ARGUMENTS = tuple(inspect.signature(AETD3.__init__).parameters)[1:-1]


@with_ga_parameters
class XTD3(EvolutionaryAlgorithm, AETD3):
    """
    X-TD3: X-DDPG's hybrid with SB3's TD3 as the learner (CEM-RL's and PDERL's): a Genetic Algorithm over actors of the
    learner's architecture beside an :class:`~sb3_xddpg.AETD3` learner; :class:`~sb3_xddpg.XDDPG` is its DDPG case.

    Every ``generation_freq`` explorer steps the learner's actor joins the population for a generation whose
    transitions feed the learner (the user guide's "What happens in a generation"); ``num_timesteps`` counts every
    environment step, and the deployed policy is ``model.champion`` (the guide's "Budget" and "The champion").

    :param policy: The policy model to use (MlpPolicy, CnnPolicy, ...)
    :param env: The explorers' environment (if registered in Gym, can be str); one explorer per env
    :param learning_rate: learning rate for adam optimizer, constant or a function of the remaining progress
    :param buffer_size: size of the explorer memory
    :param learning_starts: how many transitions (explorers' and evaluations') to collect before learning
    :param batch_size: Minibatch size for each gradient update
    :param tau: the soft update coefficient ("Polyak update", between 0 and 1)
    :param gamma: the discount factor
    :param train_freq: Update the model every ``train_freq`` explorer steps (int or tuple ``(n, "step")``)
    :param gradient_steps: How many gradient steps to do after each rollout (-1: one per explorer transition)
    :param action_noise: Base noise of the explorers (None: ``RandomWalkActionNoise(sigma=0.02, bound=0.3)``)
    :param explorer_noise_scales: Multiplier of each explorer's noise, one per env (>= 0; None: from 0.5 to 2)
    :param episodic_buffer_size: Capacity of the episodic memory (0 disables it)
    :param episodic_fraction: Fraction of each batch from the episodic memory (AE-DDPG's rho), in [0, 1]
    :param episodic_return_quantile: Quantile of recent explorer returns an episode must reach to be kept, in [0, 1]
    .. GA parameters: population_size to common_random_numbers
    :param generation_freq: Explorer steps (summed over explorers) between two generations, or before the second (>= 1)
    :param generation_freq_bounds: ``(low, high)`` explorer steps between generations, for an interval that doubles
        while the injected actor is among the fittest and halves otherwise; None: a fixed ``generation_freq``
    :param ga_share_bounds: ``(low, high)`` in (0, 1): the population's share of env steps, from ``high`` (the first
        generation ``generation_freq`` explorer steps after ``learning_starts``), halves while the injected actor is
        among the fittest, doubles otherwise (``ga/share``); None: no share rule
    :param genetic_updates_per_step: Gradient steps per environment step of a generation (>= 0; ERL's rule is 1)
    :param genetic_buffer_size: Capacity of the genetic memory (None: ``buffer_size``; 0 disables it)
    :param genetic_fraction: Fraction of each batch from the genetic memory, in [0, 1]
    :param guided_fraction: Fraction of the offspring trained on the learner's first critic (CEM-RL), in [0, 1]
    :param guided_steps: Actor-gradient steps per guided offspring, on replay batches of ``batch_size`` (1 to 100,000)
    :param guided_steps_per_step: More steps per guided offspring per env step of the last generation, in [0, 10]
    :param guided_learning_rate: Learning rate of each guided offspring's own Adam optimizer (> 0)
    :param guided_patience: Generations without a guided elite after which one row only is guided (0 to 1,000; 0: off)
    :param elite_pull: Fraction of the way the learner's actor moves toward ``pull_target`` when it beat the injected
        actor (Supe-RL's soft update), in [0, 1]; 0: never
    :param pull_target: Whom ``elite_pull`` follows, by which comparison: ``"duel"`` (the champion, in the held-out
        duel), ``"champion"`` (its held-out mean) or ``"elite"`` (the last generation's fittest)
    :param pull_margin: The pull and the hard copy need a lead in the duel above this many of its standard errors
        (``ga/lead_noise``), >= 0 (above 0: with ``pull_target="duel"``); 0: any lead
    :param copy_margin: Replace the learner's actor by the champion (ERL's hard copy) when the champion's held-out
        trial mean in the generation's duel exceeds the injected actor's by more than this, in units of return, on
        at least as many episodes (a float >= 0); None: never
    :param prescreen_candidates: Children per offspring row, screened by the learner's first critic (PGPS; 1 to 100)
    :param fitness_horizon: Steps of an evaluation episode, then the first critic's value (1 to 100,000; None: whole episodes)
    .. GA parameters: population_env to eval_timeout
    :param async_generations: Evaluate each generation in the evaluator's workers while the learner keeps training
    :param replay_buffer_class: :class:`SplitReplayBuffer` or a subclass (None: it, or ``DictSplitReplayBuffer``)
    :param replay_buffer_kwargs: Other keyword arguments of the replay buffer (not the memory settings above)
    :param optimize_memory_usage: Not supported by SplitReplayBuffer (must be False)
    :param n_steps: Must be 1 (SplitReplayBuffer stores one-step transitions)
    :param policy_delay: The actor and the target networks are updated once every ``policy_delay`` critic updates
    :param target_policy_noise: Standard deviation of the Gaussian noise added to the target policy's actions
    :param target_noise_clip: Limit of the absolute value of that noise (0: no smoothing, as DDPG)
    :param stats_window_size: Window size for the rollout logging, in explorer episodes (SB3's)
    :param tensorboard_log: the log location for tensorboard (if None, no logging)
    :param policy_kwargs: additional arguments to be passed to the policy on creation (``n_critics``: TD3's 2, DDPG's 1)
    :param verbose: Verbosity level: 0 for no output, 1 for info messages, 2 for debug messages
    :param seed: Seed for the pseudo random generators
    :param device: Device (cpu, cuda, ...) of the learner; the population is always evaluated on the CPU
    :param _init_setup_model: Whether or not to build the network at the creation of the instance
    """

    def __init__(
        self,
        policy: str | type[TD3Policy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 1e-3,
        buffer_size: int = 1_000_000,
        learning_starts: int = 100,
        batch_size: int = 256,
        tau: float = 0.005,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = -1,
        action_noise: ActionNoise | None = None,
        explorer_noise_scales: Sequence[float] | None = None,
        episodic_buffer_size: int = 100_000,
        episodic_fraction: float = 0.1,
        episodic_return_quantile: float = 0.8,
        population_size: int = 10,
        n_eval_episodes: int = 1,
        elite_fraction: float = 0.2,
        tournament_size: int = 3,
        crossover_prob: float = 0.5,
        mutation_sigma: float = MUTATION_SIGMA,
        mutation_rate: float = 0.1,
        n_champion_candidates: int = 2,
        champion_eval_episodes: int = 3,
        champion_budget: float = 0.1,
        common_random_numbers: bool = False,
        generation_freq: int = 5_000,
        generation_freq_bounds: tuple[int, int] | None = None,
        ga_share_bounds: tuple[float, float] | None = None,
        genetic_updates_per_step: float = 0.0,
        genetic_buffer_size: int | None = None,
        genetic_fraction: float = 0.3,
        guided_fraction: float = 0.5,
        guided_steps: int = 100,
        guided_steps_per_step: float = 0.0,
        guided_learning_rate: float = 1e-3,
        guided_patience: int = 3,
        elite_pull: float = 0.1,
        pull_target: str = "duel",
        pull_margin: float = 0.0,
        copy_margin: float | None = None,
        prescreen_candidates: int = 1,
        fitness_horizon: int | None = None,
        population_env: str | EnvFactory | None = None,
        evaluator: str = "auto",
        n_eval_workers: int | None = None,
        eval_timeout: float | None = None,
        async_generations: bool = False,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        n_steps: int = 1,
        policy_delay: int = 2,
        target_policy_noise: float = 0.2,
        target_noise_clip: float = 0.5,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        generation_freq_bounds = check_xtd3_args(locals())  # and again in _setup_model, for load()
        # AETD3's by name: in XDDPG's MRO the next constructor is AEDDPG's, which takes none of TD3's own arguments.
        learner = {name: value for name, value in locals().items() if name in LEARNER_ARGUMENTS}
        AETD3.__init__(self, **learner, _init_setup_model=False)
        self._store_ga_args(locals())
        self.generation_freq = generation_freq
        self.genetic_updates_per_step = genetic_updates_per_step
        self.genetic_updates = 0
        self.async_generations = async_generations
        self._pending_generation: PendingGeneration | None = None
        self._after_final_challenge = False  # in learn, from a final challenge that crowned the agent on
        self.genetic_buffer_size = genetic_buffer_size
        self.genetic_fraction = genetic_fraction
        self.guided_fraction = guided_fraction
        self.guided_steps = guided_steps
        self.guided_steps_per_step = guided_steps_per_step
        self.guided_learning_rate = guided_learning_rate
        self.guided_patience = guided_patience
        self.elite_pull = elite_pull
        self.pull_target = pull_target
        self.pull_margin = pull_margin
        self.copy_margin = copy_margin
        self.prescreen_candidates = prescreen_candidates
        self.fitness_horizon = fitness_horizon
        self.explorer_timesteps_at_last_generation = 0
        self.generation_freq_bounds = generation_freq_bounds
        self.ga_share_bounds = ga_share_bounds
        self.ga_share: float | None = None
        self.generation_interval = generation_freq
        if _init_setup_model:
            self._setup_model()

    def _memory_kwargs(self) -> dict[str, Any]:
        memory = dict(genetic_buffer_size=self.genetic_buffer_size, genetic_fraction=self.genetic_fraction)
        return {**super()._memory_kwargs(), **memory}  # genetic_buffer_size None: the buffer takes buffer_size

    def _setup_model(self) -> None:
        self._apply_hybrid_settings()  # again, for what load() restored or was given
        super()._setup_model()
        self._setup_search(learner_challenges=True)
        self._make_bridge(Logger(folder=None, output_formats=[]))

    def _make_bridge(self, logger: Logger) -> None:
        self.bridge = LearnerBridge(
            networks=self.policy, search=self.search, memory=self.replay_buffer, vec_normalize_env=self._vec_normalize_env,
            settings=BridgeSettings.from_args(vars(self)), logger=logger,
        )  # fmt: skip

    def _apply_hybrid_settings(self) -> None:
        """Check X-DDPG's own settings (at construction, ``load`` and every ``learn``) and apply the interval's."""
        self.generation_freq_bounds = check_xtd3_args(vars(self))
        bounds = self.ga_share_bounds
        if bounds is None:
            self.ga_share = None
        elif self.ga_share is None or not bounds[0] <= self.ga_share <= bounds[1]:
            self.ga_share = float(bounds[1])  # a share starts at its high bound
        if self.generation_freq_bounds is None and self.ga_share is None:  # a fixed interval
            self.generation_interval = self.generation_freq

    def _evaluator_is_async(self) -> bool:
        return self.async_generations

    def _check_settings(self) -> GASettings:
        check_xtd3_args(vars(self))
        return super()._check_settings()

    def _apply_settings(self) -> None:
        if self._pending_generation is not None:  # left by an interrupted learn(): under its own settings
            self._fold_in_generation()
        self._apply_hybrid_settings()
        super()._apply_settings()

    def set_logger(self, logger: Logger) -> None:
        super().set_logger(logger)
        if "bridge" in vars(self):
            self.bridge.logger = logger  # the bridges log where the model does

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_pending_generation", "bridge"]  # not an evaluation in flight

    def close_population_evaluator(self) -> None:
        super().close_population_evaluator()
        self._pending_generation = None  # an evaluation still running in the closed workers is dropped

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> tuple[int, BaseCallback]:
        if self._pending_generation is not None:  # left by an interrupted learn(): before counters are reset
            self._fold_in_generation()
        self._after_final_challenge = False
        if reset_num_timesteps:
            self.explorer_timesteps_at_last_generation = self.first_generation_wait
        envs_reset = reset_num_timesteps or self._last_obs is None
        # The generations join the user's callbacks, after them (see GenerationCallback).
        callbacks = [c for c in (as_callback(callback), GenerationCallback()) if c is not None]
        total_timesteps, callback = super()._setup_learn(
            total_timesteps, callbacks, reset_num_timesteps, tb_log_name, progress_bar
        )
        self._start_budget(callback, reset_num_timesteps, envs_reset)
        self._make_bridge(self.logger)
        return total_timesteps, callback

    def _update_info_buffer(self, infos: list[dict[str, Any]], dones: np.ndarray | None = None) -> None:
        super()._update_info_buffer(infos, dones)  # and the explorers' episodes that end join the budget's lengths
        if dones is not None:
            self.budget.count_explorer_episodes(dones)

    def generation_due(self) -> bool:
        """:return: Whether ``generation_interval`` explorer steps have passed since the last generation"""
        return self.explorer_timesteps - self.explorer_timesteps_at_last_generation >= self.generation_interval

    def _follow_the_learner(self, result: GenerationResult) -> None:
        """With ``generation_freq_bounds`` or ``ga_share_bounds``: the next ``generation_interval``, after ``result``."""
        if result.injected_rank is not None and not result.cut_by_budget:
            self.generation_interval, self.ga_share = next_allocation(
                self.generation_interval, self.ga_share, result.injected_rank <= max(1, self.n_elites),
                self.generation_freq_bounds, self.ga_share_bounds, self.budget.last_generation_timesteps,
            )  # fmt: skip

    def run_scheduled_generation(self) -> GenerationResult | None:
        """:return: The generation run with the learner's actor injected, or folded in (``async_generations``: the next
        is submitted); None: none, or skipped for the budget
        """
        self.explorer_timesteps_at_last_generation = self.explorer_timesteps
        folded = self._fold_in_generation() if self._pending_generation is not None else None
        budget = self.budget.generation_budget(self._total_timesteps)
        if not self.budget.generation_fits_budget(budget, self.num_timesteps):
            self.logger.record("ga/skipped_for_budget", 1)
            return folded
        collect = self.bridge.collects
        max_steps = self.budget.steps_left(budget, self.num_timesteps)
        bridged = self.bridge.may_cross()
        injected = self.bridge.injected(bridged)
        self.bridge.guide(bridged, self.num_timesteps, self.budget.last_generation_timesteps)
        if self.async_generations:
            injected_index, seeds = self.search.start_generation(injected)
            self._pending_generation = PendingGeneration.submit(
                self.search, seeds, injected_index, collect, max_steps,
                self.budget.expected_generation_cost(), self._n_updates, self.explorer_timesteps,
                self.bridge.fitness_horizon(bridged, self.num_timesteps).get("horizon"),
            )  # fmt: skip
            return folded
        kwargs = self.bridge.screen(bridged, self.num_timesteps) | self.bridge.fitness_horizon(bridged, self.num_timesteps)
        result = self.run_generation(injected, collect_transitions=collect, max_steps=max_steps, **kwargs)
        self._learn_from_generation(result)
        return result

    def final_challenge_due(self) -> bool:
        """:return: Whether the final challenge is due, before the next rollout would cut into its reserve"""
        train_freq = cast(TrainFreq, self.train_freq)  # SB3 converts it in _setup_model
        rollout = self.n_envs * (train_freq.frequency if train_freq.unit == TrainFrequencyUnit.STEP else 1)
        return self.budget.final_challenge_due(self._total_timesteps, self.num_timesteps, margin=rollout)

    @property
    def champion(self) -> Actor:
        """The individual a user deploys; after a ``learn`` that crowned none, a copy of the learner's actor (if finite)."""
        if not self.champion_state.crowned and self.learn_called:
            if non_finite_networks(actor=self.actor):
                raise ValueError(
                    f"{type(self).__name__} has no champion: {self.no_champion_reason()}; and the learner's actor, "
                    "deployed until one is crowned, holds NaN or infinite parameters (its training diverged)"
                )
            return self.individual(actor_to_vector(self.actor))
        return super().champion

    @property
    def first_generation_wait(self) -> int:
        """Explorer steps before a fresh ``learn``'s first interval counts: ``learning_starts`` under a share (it
        follows a learner that trains), else 0."""
        return self.learning_starts if self.ga_share is not None else 0

    def _first_generation_budget(self) -> str:
        return self.budget.first_generation_hint(self.generation_interval, self.first_generation_wait)

    def play_final_challenge(self, total_timesteps: int) -> FinalChallenge:
        """The final challenge, played after the updates its held-out steps earn; a crowned agent trains no more in learn.

        :param total_timesteps: The budget ``learn`` works to
        :return: The final challenge (:meth:`~sb3_xddpg.common.search.GeneticSearch.play_final_challenge`), the learner first
        """
        if self._pending_generation is not None:
            self._fold_in_generation()  # it may change the champion
        cost = self.budget.expected_final_challenge_cost(total_timesteps) or 0
        prepaid = min(cost, self.budget.steps_left(total_timesteps, self.num_timesteps))
        self._learn_from_evaluation(None, prepaid)
        agent = self.bridge.injected(self.bridge.may_cross())
        result = self._final_challenge(total_timesteps, self.bridge.collects, agent)
        crowned = agent is not None and result.crowned and th.equal(self.champion_state.params, agent.to("cpu", th.float32))
        self._after_final_challenge = crowned  # the deployed agent is the actor learn ends with
        self._learn_from_evaluation(result.transitions(), max(0, result.n_steps - prepaid))  # (crowned: no updates)
        return result

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        if not self._after_final_challenge:
            super().train(gradient_steps, batch_size)

    def _fold_in_generation(self) -> GenerationResult:
        """Wait for the submitted generation's evaluation and apply it as the synchronous loop would have."""
        pending = self._pending_generation
        assert pending is not None
        self._pending_generation = None
        rollout = pending.evaluation.result()
        # The explorers stepped during the evaluation: what is left now bounds its held-out episodes.
        left = self.budget.steps_left(self.budget.generation_budget(self._total_timesteps), self.num_timesteps)
        result = self.finish_generation(
            rollout,
            pending.injected_index,
            self._n_updates - pending.n_updates_at_submission,
            max_steps=min(pending.max_steps, left),
            collect_transitions=self.bridge.collects,
            **self.bridge.screen(not self.bridge.diverged(), self.num_timesteps),
            value=self.bridge.fitness_horizon(not self.bridge.diverged(), self.num_timesteps).get("value"),
        )
        self.logger.record("ga/gradient_steps_during_eval", result.gradient_steps_during_evaluation)
        self._learn_from_generation(result)
        return result

    def _learn_from_generation(self, result: GenerationResult) -> None:
        """What follows a generation run or folded in: the bridges, its gradient steps, the next interval, the log."""
        self.bridge.after_generation(result)
        self._learn_from_evaluation(result.transitions(), result.n_steps)
        self._follow_the_learner(result)
        self.logger.record("ga/generation_interval", self.generation_interval)
        if self.ga_share is not None:
            self.logger.record("ga/share", self.ga_share)
        self.logger.record("ga/explorer_timesteps", self.explorer_timesteps)
        self._record_memory_sizes()
        self.logger.dump(step=self.num_timesteps)

    def _learn_from_evaluation(self, transitions: Transitions | None, n_steps: int) -> None:
        """:param transitions: An evaluation's transitions, for the genetic memory (None: none collected)
        :param n_steps: Its env steps, which earn ``genetic_updates_per_step`` gradient steps each
        """
        if self.bridge.collects and transitions is not None:
            self.replay_buffer.add_genetic(transitions)
        counted = 0 if self._after_final_challenge else min(n_steps, self.num_timesteps - self.learning_starts)
        n_updates = round(self.genetic_updates_per_step * max(0, counted))
        if n_updates > 0:
            self.train(gradient_steps=n_updates, batch_size=self.batch_size)
            self.policy.set_training_mode(False)  # back to acting, as collect_rollouts left it
            self.genetic_updates += n_updates
        self.logger.record("train/genetic_updates", self.genetic_updates)
        self.logger.record("train/explorer_updates", self._n_updates - self.genetic_updates)
        self._update_current_progress_remaining(self.num_timesteps, self._total_timesteps)

    def _on_step(self) -> None:
        super()._on_step()
        # Fold a finished evaluation in as soon as it is there, or wait for it once the steps it left are taken.
        pending, steps = self._pending_generation, self.explorer_timesteps
        if pending is not None and (pending.evaluation.ready() or pending.allowance_spent(steps, self.n_envs)):
            self._fold_in_generation()

    def learn(
        self: SelfXTD3,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "XTD3",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfXTD3:
        """
        SB3's ``learn``, with the generations; ``total_timesteps`` and the settings are checked first.

        :param total_timesteps: Environment steps, explorers' and evaluations': an int, or a whole float such as 1e5
        :param callback: Callback(s) called at every explorer step (SB3's)
        :param log_interval: Log every ``log_interval`` explorer episodes (SB3's)
        :param tb_log_name: Name of the run for TensorBoard logging
        :param reset_num_timesteps: Whether or not to reset the current timestep number (used in logging)
        :param progress_bar: Display a progress bar using tqdm and rich
        :return: The trained model
        :raises ValueError: naming ``total_timesteps``, or a setting changed to a value construction would refuse
        """
        total_timesteps = self._start_learn(total_timesteps)
        super().learn(total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar)
        if self._pending_generation is not None:
            self._fold_in_generation()  # learn() returns with every submitted generation applied
        self._after_final_challenge = False
        self._finish_learn(f"model.champion {self.bridge.deployed_until_crowned()}")
        return self
