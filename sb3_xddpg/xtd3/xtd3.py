from collections.abc import Sequence
from typing import Any, TypeVar, cast

import numpy as np
import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule, TrainFreq, TrainFrequencyUnit
from stable_baselines3.td3.policies import Actor, TD3Policy

from sb3_xddpg.aetd3 import AETD3
from sb3_xddpg.common.callbacks import GenerationCallback, as_callback
from sb3_xddpg.common.checks import MUTATION_SIGMA, PULL_TARGETS, GASettings, check_xtd3_args
from sb3_xddpg.common.docstrings import with_ga_parameters
from sb3_xddpg.common.evaluation import EnvFactory, Transitions
from sb3_xddpg.common.evolution import EvolutionaryAlgorithm
from sb3_xddpg.common.notices import warn
from sb3_xddpg.common.population import actor_to_vector
from sb3_xddpg.common.results import FinalChallenge, GenerationResult
from sb3_xddpg.xtd3.bridges import non_finite_networks, pull_toward, score_on_critic, train_on_critic
from sb3_xddpg.xtd3.pending import PendingGeneration, next_generation_interval

SelfXTD3 = TypeVar("SelfXTD3", bound="XTD3")


@with_ga_parameters
class XTD3(EvolutionaryAlgorithm, AETD3):
    """
    X-TD3: X-DDPG's hybrid with SB3's TD3 as the learner, the learner of CEM-RL and PDERL: a Genetic Algorithm over
    actors of the learner's architecture (TD3's actor is DDPG's) run beside an :class:`~sb3_xddpg.AETD3` learner. TD3's
    own arguments (``policy_delay``, ``target_policy_noise``, ``target_noise_clip``, ``n_critics`` in
    ``policy_kwargs``) work as in SB3, with TD3's defaults; :class:`~sb3_xddpg.XDDPG` is the special case that fixes
    them as SB3's DDPG does.

    Every ``generation_freq`` explorer steps one generation runs, at the end of SB3's rollout (a
    :class:`~sb3_xddpg.common.callbacks.GenerationCallback` after the user's callbacks: the rollout's transitions
    are stored first, and no generation runs after a callback stopped training):

    1. **Gradient Bias**: a copy of the learner's current actor replaces the last row of the population (the
       offspring of the weakest selected parent; elites are never replaced);
    2. the GA's generation (:class:`~sb3_xddpg.common.search.GeneticSearch`): every individual plays
       ``n_eval_episodes`` episodes without noise, with observations normalized as the learner's; the champion is
       challenged on held-out episodes; the fittest survive and the others are replaced by offspring;
    3. the transitions of all these episodes go to the genetic memory of the :class:`~sb3_xddpg.SplitReplayBuffer`,
       from which ``genetic_fraction`` of each batch is drawn, and the learner takes
       ``round(genetic_updates_per_step * n)`` gradient steps for the generation's ``n`` environment steps (ERL's
       rule is 1; steps before ``learning_starts`` earn none). The explorers earn one gradient step per transition
       (``gradient_steps=-1``); ``train/explorer_updates`` and ``train/genetic_updates`` count the two kinds.

    ``num_timesteps`` counts every environment step, explorers' and evaluations' (``learn(T)`` means T
    environment interactions, and ``learning_starts`` counts both kinds); ``explorer_timesteps`` and
    ``eval_timesteps`` hold the two parts. Callbacks' ``on_step`` runs once per explorer step (VecEnv step), so
    ``EvalCallback(eval_freq=...)`` / ``CheckpointCallback(save_freq=...)`` count explorer steps. Generations never
    pass ``T`` (the budget rule, :class:`~sb3_xddpg.common.budget.StepBudget`); with ``n`` explorers the last
    explorer step may pass it by ``n - 1``, as SB3's DDPG's does.

    With ``async_generations=True`` a generation is evaluated in the evaluator's workers while the learner goes on
    training, and folded in at the first explorer step after it has finished (waiting for it at the next generation
    point, and before ``learn`` returns): the steps taken meanwhile do not see its transitions yet, and its injected
    actor is the one of its submission. It needs workers (``"auto"`` then means worker processes);
    ``evaluator="in_process"`` is refused. See the user guide's "What happens in a generation".

    ``predict`` acts with the learner's actor, as in SB3. **The deployed policy** is ``model.champion``, chosen on
    held-out episodes; near the end of ``learn`` the learner's actor and the fittest elites challenge it (the final
    challenge: the user guide's "The champion" says what it promises, measured).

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
    :param action_noise: Base noise of the explorers (None: ``RandomWalkActionNoise(sigma=0.02, bound=0.3)``); an
        :class:`~sb3_xddpg.common.noise.ExplorerActionNoise` with one scale per env, without
        ``explorer_noise_scales``, is taken as it is, its scales becoming ``explorer_noise_scales``
    :param explorer_noise_scales: Multiplier of each explorer's noise, one per env (>= 0); None: spread from
        0.5 to 2 (1 for a single explorer). ``load`` keeps the saved scales; with an env of another number of envs
        it refuses them, and takes new ones as ``load(path, env, explorer_noise_scales=[...] or None)``
    :param episodic_buffer_size: Capacity of the episodic memory (0 disables it)
    :param episodic_fraction: Fraction of each batch from the episodic memory (AE-DDPG's rho), in [0, 1]
    :param episodic_return_quantile: Quantile of recent explorer returns an episode must reach to enter the
        episodic memory, in [0, 1]
    .. GA parameters: population_size to common_random_numbers
    :param generation_freq: Explorer steps (summed over explorers) between two generations (>= 1); with
        ``generation_freq_bounds``, those before the second generation
    :param generation_freq_bounds: ``(low, high)`` explorer steps between generations, around
        ``generation_freq``, for an interval that follows the learner: doubled after a generation in which the
        injected actor ranks among the ``max(1, n_elites)`` fittest, halved after one in which it does not, kept
        within the bounds (``generation_interval``). So the explorers get more of the steps while the learner's actor
        wins in the population and fewer while the GA's individuals beat it. None: a fixed ``generation_freq``
    :param genetic_updates_per_step: Gradient steps the learner takes after each generation per environment step
        of the generation (a finite number >= 0; ERL's rule is 1)
    :param genetic_buffer_size: Capacity of the genetic memory (None: ``buffer_size``; 0 disables it)
    :param genetic_fraction: Fraction of each batch from the genetic memory, in [0, 1]
    :param guided_fraction: Fraction of each generation's offspring that take ``guided_steps`` actor-gradient steps on
        the learner's (first) critic before evaluation, in [0, 1] (CEM-RL: 0.5); none before ``learning_starts``;
        0: none
    :param guided_steps: Actor-gradient steps per guided offspring, on replay batches of ``batch_size`` (1 to 100,000)
    :param guided_learning_rate: Learning rate of each guided offspring's own Adam optimizer (> 0)
    :param guided_patience: Generations in a row in which no guided offspring became an elite, after which only one
        offspring row is guided (a probe) until a guided row is an elite again, so that a critic that misleads gives
        its rows back to crossover and mutation (0 to 1,000; 0: ``guided_fraction`` always)
    :param elite_pull: Fraction of the way the learner's actor moves toward ``pull_target`` after a generation in
        which the target's unbiased return beat the injected actor's (Supe-RL's soft update), in [0, 1]; 0: never
    :param pull_target: What ``elite_pull`` pulls toward, and when: ``"champion"``, when its held-out mean beat the
        injected actor's return in the generation (``injected_beaten``); ``"duel"``, the champion when it beat the
        injected actor in the generation's held-out duel, the injected actor on ``champion_eval_episodes`` held-out
        episodes too (``injected_beaten_in_duel``); or ``"elite"``, the last generation's fittest (the population's
        first row), when its return in this generation beat the injected actor's (``injected_beaten_by_elite``)
    :param prescreen_candidates: Children made per offspring row: of all of them, the offspring are those the
        learner's (first) critic scores highest on a replay batch (PGPS's pre-screening; 1 to 100); 1: every child is
        kept. None are screened before ``learning_starts``
    .. GA parameters: population_env to eval_timeout
    :param async_generations: Evaluate each generation in the workers while the learner keeps training, folding
        its fitness and transitions in when they arrive (see above); False: the synchronous loop
    :param replay_buffer_class: Must be :class:`SplitReplayBuffer` or a subclass (None: SplitReplayBuffer, or
        :class:`~sb3_xddpg.common.buffers.DictSplitReplayBuffer` for a Dict observation space)
    :param replay_buffer_kwargs: Other keyword arguments of the replay buffer (not the memory settings above)
    :param optimize_memory_usage: Not supported by SplitReplayBuffer (must be False)
    :param n_steps: Must be 1 (SplitReplayBuffer stores one-step transitions)
    :param policy_delay: The actor and the target networks are updated once every ``policy_delay`` critic updates,
        explorers' and generations' alike (TD3's delayed policy updates; 1: at every update, as DDPG)
    :param target_policy_noise: Standard deviation of the Gaussian noise added to the target policy's actions
        (TD3's target policy smoothing)
    :param target_noise_clip: Limit of the absolute value of that noise (0: no smoothing, as DDPG)
    :param stats_window_size: Window size for the rollout logging, in explorer episodes (SB3's)
    :param tensorboard_log: the log location for tensorboard (if None, no logging)
    :param policy_kwargs: additional arguments to be passed to the policy on creation (``n_critics``: the number of
        critics, by default TD3's 2, or DDPG's 1 for the DDPG classes; the individuals have the actor's architecture)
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
        genetic_updates_per_step: float = 0.0,
        genetic_buffer_size: int | None = None,
        genetic_fraction: float = 0.3,
        guided_fraction: float = 0.5,
        guided_steps: int = 100,
        guided_learning_rate: float = 1e-3,
        guided_patience: int = 3,
        elite_pull: float = 0.1,
        pull_target: str = "duel",
        prescreen_candidates: int = 1,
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
        # AETD3's constructor by name: in XDDPG's MRO the next class with one is AEDDPG, whose constructor takes
        # none of TD3's own arguments (XDDPG passes DDPG's settings here instead).
        AETD3.__init__(
            self,
            policy=policy,
            env=env,
            learning_rate=learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            action_noise=action_noise,
            explorer_noise_scales=explorer_noise_scales,
            episodic_buffer_size=episodic_buffer_size,
            episodic_fraction=episodic_fraction,
            episodic_return_quantile=episodic_return_quantile,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=optimize_memory_usage,
            n_steps=n_steps,
            policy_delay=policy_delay,
            target_policy_noise=target_policy_noise,
            target_noise_clip=target_noise_clip,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
        self._store_ga_args(locals())
        self.generation_freq = generation_freq
        self.genetic_updates_per_step = genetic_updates_per_step
        self.genetic_updates = 0
        self.async_generations = async_generations
        self._pending_generation: PendingGeneration | None = None
        self.genetic_buffer_size = genetic_buffer_size
        self.genetic_fraction = genetic_fraction
        self.guided_fraction = guided_fraction
        self.guided_steps = guided_steps
        self.guided_learning_rate = guided_learning_rate
        self.guided_patience = guided_patience
        self.elite_pull = elite_pull
        self.pull_target = pull_target
        self.prescreen_candidates = prescreen_candidates
        self.explorer_timesteps_at_last_generation = 0
        self.generation_freq_bounds = generation_freq_bounds
        self.generation_interval = generation_freq
        if _init_setup_model:
            self._setup_model()

    def _memory_kwargs(self) -> dict[str, Any]:
        kwargs = super()._memory_kwargs()
        kwargs.update(
            genetic_buffer_size=self.genetic_buffer_size,  # None: the buffer takes buffer_size
            genetic_fraction=self.genetic_fraction,
        )
        return kwargs

    def _setup_model(self) -> None:
        # Again, as the constructor checks them, for what load() restored or was given (keywords, custom_objects).
        self._apply_hybrid_settings()
        super()._setup_model()
        self._setup_search(learner_challenges=True)

    def _apply_hybrid_settings(self) -> None:
        """
        Check X-DDPG's own settings as the model holds them (:func:`~sb3_xddpg.common.checks.check_xtd3_args`) and
        apply ``generation_freq`` (the interval, when it is fixed): in ``_setup_model`` (construction, ``load``) and at
        the start of every ``learn``, so that a setting changed in between is used, or refused by name, as ``load``
        would use or refuse it.

        :raises ValueError: naming the offending parameter and what is allowed
        """
        self.generation_freq_bounds = check_xtd3_args(vars(self))
        if self.generation_freq_bounds is None:  # a fixed interval
            self.generation_interval = self.generation_freq

    def _evaluator_is_async(self) -> bool:
        return self.async_generations

    def _check_settings(self) -> GASettings:
        check_xtd3_args(vars(self))
        return super()._check_settings()

    def _apply_settings(self) -> None:
        if self._pending_generation is not None:
            # Left by a learn() that was interrupted: folded in under the settings it was submitted with.
            self._fold_in_generation()
        self._apply_hybrid_settings()
        super()._apply_settings()

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_pending_generation"]  # an evaluation in flight is not saved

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
        if self._pending_generation is not None:
            # Left by a learn() that was interrupted: fold it in before counters are reset.
            self._fold_in_generation()
        if reset_num_timesteps:
            self.explorer_timesteps_at_last_generation = 0
        envs_reset = reset_num_timesteps or self._last_obs is None
        # The generations join the user's callbacks, after them (see GenerationCallback).
        callbacks = [c for c in (as_callback(callback), GenerationCallback()) if c is not None]
        total_timesteps, callback = super()._setup_learn(
            total_timesteps, callbacks, reset_num_timesteps, tb_log_name, progress_bar
        )
        self._start_budget(callback, reset_num_timesteps, envs_reset)
        return total_timesteps, callback

    def _update_info_buffer(self, infos: list[dict[str, Any]], dones: np.ndarray | None = None) -> None:
        """SB3's, called at every explorer step; the lengths of the explorers' episodes that ``dones`` ends join the
        budget's ``explorer_episode_lengths``, whatever wrappers the env has."""
        super()._update_info_buffer(infos, dones)
        if dones is not None:
            self.budget.count_explorer_episodes(dones)

    def generation_due(self) -> bool:
        """
        :return: Whether ``generation_interval`` explorer steps (``generation_freq``, or with
            ``generation_freq_bounds`` what the last generation left) have passed since the last generation.
        """
        return self.explorer_timesteps - self.explorer_timesteps_at_last_generation >= self.generation_interval

    def _follow_the_learner(self, result: GenerationResult) -> None:
        """With ``generation_freq_bounds``: double ``generation_interval`` if the injected actor of ``result`` ranks
        among the ``max(1, n_elites)`` fittest, else halve it, within the bounds; a generation cut by the budget
        changes nothing."""
        if self.generation_freq_bounds is not None and result.injected_rank is not None and not result.cut_by_budget:
            won = result.injected_rank <= max(1, self.n_elites)
            self.generation_interval = next_generation_interval(self.generation_interval, self.generation_freq_bounds, won)

    def run_scheduled_generation(self) -> GenerationResult | None:
        """
        Run one generation with the learner's current actor injected, store its transitions in the genetic memory and
        take its gradient steps; called by :class:`~sb3_xddpg.common.callbacks.GenerationCallback`. Skipped
        (returns None) when its expected cost does not fit :meth:`generation_budget`.

        With ``async_generations``: first fold in the generation still running, if any (waiting for it), then
        submit the next one and return without waiting for it.

        :return: The generation run (synchronous) or folded in (asynchronous) by this call, or None
        """
        self.explorer_timesteps_at_last_generation = self.explorer_timesteps
        folded = self._fold_in_generation() if self._pending_generation is not None else None
        budget = self.budget.generation_budget(self._total_timesteps)
        if not self.budget.generation_fits_budget(budget, self.num_timesteps):
            self.logger.record("ga/skipped_for_budget", 1)
            return folded
        collect = self.replay_buffer.genetic is not None
        max_steps = self.budget.steps_left(budget, self.num_timesteps)
        bridged = self._learner_may_cross()
        injected = actor_to_vector(self.actor) if bridged else None
        if bridged and self.guided_fraction > 0 and self.num_timesteps >= self.learning_starts:
            guided, non_finite = self.search.guide_offspring(
                self._train_on_critic, self.guided_fraction, patience=self.guided_patience
            )
            self.logger.record("ga/guided", len(guided))
            self.logger.record("ga/guided_non_finite", len(non_finite))
            if non_finite:
                warn(
                    "Guided offspring came out of their actor-gradient steps on the learner's critic with non-finite "
                    "parameters: they are evaluated as crossover and mutation made them, not marked guided, and "
                    f"counted as ga/guided_non_finite. Lower guided_learning_rate ({self.guided_learning_rate}) or "
                    f"guided_steps ({self.guided_steps}), or look for non-finite values in the learner's critic",
                    RuntimeWarning,
                )
        if self.async_generations:
            injected_index, seeds = self.search.start_generation(injected)
            self._pending_generation = PendingGeneration.submit(
                self.search, seeds, injected_index, collect, max_steps,
                self.budget.expected_generation_cost(), self._n_updates, self.explorer_timesteps,
            )  # fmt: skip
            return folded
        result = self.run_generation(injected, collect_transitions=collect, max_steps=max_steps, **self._offspring_screen())
        self._learn_from_generation(result)
        return result

    def _learner_may_cross(self) -> bool:
        """
        Whether the learner may cross the bridges to the population now: whether its actor and critic hold only finite
        parameters. One that does not (its training diverged) is not injected, guides and screens no offspring, is
        never pulled and does not play the final challenge: the population goes on as a GA's. Logged as
        ``ga/learner_non_finite`` (1: it may not), and warned about.

        :return: Whether it may
        """
        diverged = self._diverged_networks()
        self.logger.record("ga/learner_non_finite", int(bool(diverged)))
        if diverged:
            warn(
                f"The learner's {' and '.join(diverged)} hold NaN or infinite parameters: its training diverged. It is "
                "no longer injected into the population, guides and screens no offspring and plays no final challenge; "
                "the population goes on as a GA's (ga/learner_non_finite is 1). Lower learning_rate "
                f"({self.learning_rate}) or scale the rewards (VecNormalize(norm_reward=True))",
                RuntimeWarning,
            )
        return not diverged

    def _diverged_networks(self) -> list[str]:
        """:return: Which of the learner's actor and critic hold a NaN or infinite parameter (none: it may cross)"""
        return non_finite_networks(actor=self.actor, critic=self.critic)

    def _replay_observations(self) -> th.Tensor:
        """:return: A batch of ``batch_size`` replay states, normalized as the learner sees them"""
        return self.replay_buffer.sample(self.batch_size, env=self._vec_normalize_env).observations

    def _train_on_critic(self, rows: th.Tensor) -> th.Tensor:
        """
        :return: ``rows`` after ``guided_steps`` actor-gradient steps each on the learner's first critic, on replay
            batches of ``batch_size`` (:func:`~sb3_xddpg.xtd3.bridges.train_on_critic`)
        """
        return train_on_critic(
            rows, self.actor, self.critic, self._replay_observations, self.guided_steps, self.guided_learning_rate
        )

    def _offspring_screen(self) -> dict[str, Any]:
        """
        :return: The arguments of a generation's pre-screening (``prescreen_candidates`` children per offspring
            row, scored on the learner's first critic by :func:`~sb3_xddpg.xtd3.bridges.score_on_critic`), none
            before ``learning_starts`` or from a learner with non-finite parameters; logged as ``ga/prescreened``
            (1 when screened)
        """
        screened = (
            self.prescreen_candidates > 1 and self.num_timesteps >= self.learning_starts and not self._diverged_networks()
        )
        self.logger.record("ga/prescreened", int(screened))
        if not screened:
            return {}
        observations = self._replay_observations()

        def score(children: th.Tensor) -> th.Tensor:
            return score_on_critic(children, self.actor, self.critic, observations)

        return dict(n_candidates=self.prescreen_candidates, score=score)

    def _pull_toward_elite(self, result: GenerationResult) -> None:
        """With ``elite_pull``: after a generation in which ``pull_target`` beat the injected actor (the champion:
        ``injected_beaten``, or in the duel ``injected_beaten_in_duel``; the last generation's fittest:
        ``injected_beaten_by_elite``), move the learner's actor ``elite_pull`` of the way toward it."""
        if self.pull_target == "champion":
            beaten, target = result.injected_beaten, self.search.champion.params
        elif self.pull_target == "duel":
            beaten, target = result.injected_beaten_in_duel, self.search.champion.params
        elif self.pull_target == "elite":
            beaten, target = result.injected_beaten_by_elite, result.population[0]
        else:  # learn checks it first (check_xtd3_args): no unknown value is taken for a known one
            raise ValueError(f"pull_target must be one of {PULL_TARGETS}, got {self.pull_target!r}")
        pulled = self.elite_pull > 0 and beaten
        if pulled:
            pull_toward(self.actor, target, self.elite_pull)
        self.logger.record("ga/pulled", int(pulled))

    def final_challenge_due(self) -> bool:
        """
        :return: Whether the final challenge is to be played now: before the next rollout's explorer steps would
            cut into its reserve (see :meth:`~sb3_xddpg.common.budget.StepBudget.final_challenge_due`)
        """
        train_freq = cast(TrainFreq, self.train_freq)  # SB3 converts it in _setup_model
        rollout = self.n_envs * (train_freq.frequency if train_freq.unit == TrainFrequencyUnit.STEP else 1)
        return self.budget.final_challenge_due(self._total_timesteps, self.num_timesteps, margin=rollout)

    @property
    def champion(self) -> Actor:
        """
        The individual a user deploys (see :meth:`~sb3_xddpg.common.evolution.EvolutionaryAlgorithm.champion`); after a
        ``learn`` that crowned none (a budget too small for a generation, or no finite return), a copy of the
        learner's actor, which ``learn`` then warns about.

        :raises ValueError: before any ``learn``, and after one that crowned none when the learner's actor holds a NaN
            or infinite parameter (its training diverged), saying why none was crowned
        """
        if not self.champion_state.crowned and self.learn_called:
            if "actor" in self._diverged_networks():
                raise ValueError(
                    f"{type(self).__name__} has no champion: {self.no_champion_reason()}; and the learner's actor, "
                    "deployed until one is crowned, holds NaN or infinite parameters (its training diverged)"
                )
            return self.individual(actor_to_vector(self.actor))
        return super().champion

    def _first_generation_budget(self) -> str:
        cost = self.budget.expected_generation_cost()
        every = f"generations come every {self.generation_interval} explorer steps"
        if cost is None:
            return f": {every}, and none starts while its cost is unknown (the env's episodes have no TimeLimit)"
        return (
            f": {every} and one costs about {cost} env steps, so a budget of about {self.generation_interval + cost} "
            "would hold one"
        )

    def play_final_challenge(self, total_timesteps: int) -> FinalChallenge:
        """
        The final challenge (:meth:`~sb3_xddpg.common.search.GeneticSearch.play_final_challenge`) with the learner's
        actor first; its transitions go to the genetic memory and earn their gradient steps as a generation's do.

        :param total_timesteps: The budget ``learn`` works to
        :return: What happened
        """
        if self._pending_generation is not None:
            self._fold_in_generation()  # it may change the champion
        collect = self.replay_buffer.genetic is not None
        agent = actor_to_vector(self.actor) if self._learner_may_cross() else None
        result = self._final_challenge(total_timesteps, collect, agent=agent)
        parts = [r.transitions for r in result.held_out if r.transitions is not None]
        transitions = Transitions.concatenate(parts) if parts else None
        self._learn_from_evaluation(transitions, sum(r.n_steps for r in result.held_out))
        return result

    def _fold_in_generation(self) -> GenerationResult:
        """Wait for the submitted generation's evaluation and apply it as the synchronous loop would have."""
        pending = self._pending_generation
        assert pending is not None
        self._pending_generation = None
        rollout = pending.evaluation.result()
        result = self.finish_generation(
            rollout,
            pending.injected_index,
            self._n_updates - pending.n_updates_at_submission,
            # The explorers stepped during the evaluation: what is left now bounds its held-out episodes.
            max_steps=min(
                pending.max_steps,
                self.budget.steps_left(self.budget.generation_budget(self._total_timesteps), self.num_timesteps),
            ),
            collect_transitions=self.replay_buffer.genetic is not None,
            **self._offspring_screen(),
        )
        self.logger.record("ga/gradient_steps_during_eval", result.gradient_steps_during_evaluation)
        self._learn_from_generation(result)
        return result

    def _learn_from_generation(self, result: GenerationResult) -> None:
        """What follows a generation that has been run or folded in: its transitions in the genetic memory, its
        gradient steps (:meth:`_learn_from_evaluation`), the next generation's interval, and the log dumped."""
        self._pull_toward_elite(result)
        self._learn_from_evaluation(result.transitions(), result.n_steps)
        self._follow_the_learner(result)
        self.logger.record("ga/generation_interval", self.generation_interval)
        self.logger.record("ga/explorer_timesteps", self.explorer_timesteps)
        self._record_memory_sizes()
        self.logger.dump(step=self.num_timesteps)

    def _learn_from_evaluation(self, transitions: Transitions | None, n_steps: int) -> None:
        """
        What the learner takes from evaluation steps, a generation's or the final challenge's: their transitions in
        the genetic memory, and ``round(genetic_updates_per_step * n)`` gradient steps, where ``n`` counts the steps
        taken after ``learning_starts`` (SB3's rule for explorer steps: none earns an update before learning starts).

        :param transitions: The evaluation's transitions (None: none collected)
        :param n_steps: Its environment steps
        """
        if self.replay_buffer.genetic is not None and transitions is not None:
            self.replay_buffer.add_genetic(transitions)
        counted = min(n_steps, self.num_timesteps - self.learning_starts)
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
        # Asynchronous generations: fold a finished evaluation in as soon as it is there (a poll, no waiting), or
        # wait for it once the explorers have taken the steps it left them.
        pending = self._pending_generation
        if pending is not None and (
            pending.evaluation.ready() or pending.allowance_spent(self.explorer_timesteps, self.n_envs)
        ):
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
        SB3's ``learn``, with the generations; first ``total_timesteps`` is checked and the settings as the model holds
        them now are checked and applied (see the user guide's Reliability, "Settings between learn calls").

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
        super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )
        if self._pending_generation is not None:
            self._fold_in_generation()  # learn() returns with every submitted generation applied
        if "actor" in self._diverged_networks():
            self._finish_learn("model.champion raises until one is: the learner's actor holds NaN or infinite parameters")
        else:
            self._finish_learn("model.champion is the learner's actor until one is crowned")
        return self
