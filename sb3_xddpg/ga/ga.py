import sys
import time
from typing import Any, ClassVar, TypeVar

import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback

from sb3_xddpg.common.callbacks import warn_generation_counted_frequencies
from sb3_xddpg.common.checks import MUTATION_SIGMA, check_box_action_space
from sb3_xddpg.common.docstrings import with_ga_parameters
from sb3_xddpg.common.evaluation.envs import EnvFactory
from sb3_xddpg.common.evolution import EvolutionaryAlgorithm
from sb3_xddpg.common.loading import CheckedLoadMixin
from sb3_xddpg.common.persistence import AtomicSaveMixin
from sb3_xddpg.common.population import vector_to_actor
from sb3_xddpg.ga.policies import CnnPolicy, GAPolicy, MlpPolicy, MultiInputPolicy, check_policy_kwargs

SelfGA = TypeVar("SelfGA", bound="GA")


@with_ga_parameters
class GA(AtomicSaveMixin, CheckedLoadMixin, EvolutionaryAlgorithm):
    """
    Genetic Algorithm over DDPG-architecture actors, without gradients: the baseline of Section 3 of "Gradient Bias to
    solve the Generalization Limit of Genetic Algorithms through hybridization with Reinforcement Learning".

    Each generation evaluates, selects and breeds the population (the user guide's "What happens in a generation");
    ``predict`` acts with the champion, ``model.champion`` (the guide's "The champion"); ``num_timesteps`` counts
    every evaluation step, and callbacks run once per generation (the guide's "Counting environment steps").

    :param policy: The policy model to use (MlpPolicy, CnnPolicy, MultiInputPolicy, or a :class:`GAPolicy` subclass)
    :param env: The environment (only its spaces and spec are used unless ``population_env`` is given)
    .. GA parameters: population_size to eval_timeout
    :param stats_window_size: Window size for the rollout logging (SB3)
    :param tensorboard_log: The log location for tensorboard (if None, no logging)
    :param policy_kwargs: Additional arguments to be passed to the policy on creation (e.g. ``net_arch``)
    :param verbose: Verbosity level: 0 for no output, 1 for info messages, 2 for debug messages
    :param seed: Seed for the pseudo random generators
    :param device: Device (cpu, cuda, ...) the policy lives on; the population is always evaluated on the CPU
    :param _init_setup_model: Whether or not to build the network at the creation of the instance
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MlpPolicy,
        "CnnPolicy": CnnPolicy,
        "MultiInputPolicy": MultiInputPolicy,
    }
    policy: GAPolicy

    def __init__(
        self,
        policy: str | type[GAPolicy],
        env: GymEnv | str,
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
        common_random_numbers: bool = True,
        population_env: str | EnvFactory | None = None,
        evaluator: str = "auto",
        n_eval_workers: int | None = None,
        eval_timeout: float | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        env = check_box_action_space(env, verbose)
        super().__init__(
            policy,
            env,
            learning_rate=0.0,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            support_multi_env=True,
            seed=seed,
            supported_action_spaces=(spaces.Box,),
        )
        self._store_ga_args(locals())
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        check_policy_kwargs(self.policy_class, self.policy_kwargs)
        policy = self.policy_class(self.observation_space, self.action_space, self.lr_schedule, **self.policy_kwargs)
        if not isinstance(policy, GAPolicy):
            raise ValueError(f"policy must be a GAPolicy (or a subclass), got {type(policy).__name__}")
        self.policy = policy.to(self.device)
        self._setup_search(learner_challenges=False)

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> tuple[int, BaseCallback]:
        total_timesteps, callback = super()._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        self._start_budget(callback, reset_num_timesteps, envs_reset=True)  # no explorer: no episode goes on
        budget = self.budget.steps_left(total_timesteps, self.num_timesteps)
        warn_generation_counted_frequencies(callback, self._expected_generations(budget), budget)
        return total_timesteps, callback

    def _expected_generations(self, budget: int) -> int | None:
        """:return: About how many generations ``budget`` steps allow at a generation's expected cost (None: unknown)"""
        cost = self.budget.expected_generation_cost()
        return None if cost is None else budget // cost

    def learn(
        self: SelfGA,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "GA",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfGA:
        """
        Evolve the population for ``total_timesteps`` environment steps (all evaluation steps).

        :param total_timesteps: Budget of environment steps: an int, or a whole float such as 1e5
        :param callback: Callback(s) called once per generation
        :param log_interval: Dump the logs every ``log_interval`` generations
        :param tb_log_name: Name of the run for TensorBoard logging
        :param reset_num_timesteps: Whether or not to reset the current timestep number (used in logging)
        :param progress_bar: Display a progress bar using tqdm and rich
        :return: The trained model
        :raises ValueError: naming ``total_timesteps``, or a setting changed to a value construction would refuse
        """
        total_timesteps = self._start_learn(total_timesteps)
        total_timesteps, callback = self._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        callback.on_training_start(locals(), globals())
        steps = self.budget
        while True:
            # The final challenge comes before a generation would cut into its reserve.
            if steps.final_challenge_due(total_timesteps, self.num_timesteps, margin=steps.expected_generation_cost() or 0):
                self.play_final_challenge(total_timesteps)
                vector_to_actor(self.champion_params, self.policy.actor)
            budget = steps.generation_budget(total_timesteps)
            if not steps.generation_can_start(budget, self.num_timesteps):
                break
            result = self.run_generation(max_steps=steps.steps_left(budget, self.num_timesteps))
            vector_to_actor(self.champion_params, self.policy.actor)
            self._update_current_progress_remaining(self.num_timesteps, total_timesteps)
            callback.update_locals(locals())
            continue_training = callback.on_step()
            self._show_progress()  # SB3's progress bar took the call for n_envs steps
            if not continue_training:
                break
            if log_interval is not None and self.generation % log_interval == 0:
                self.dump_logs()
        callback.on_training_end()
        self._finish_learn("model.champion raises until one is: learn on with a larger budget")
        return self

    def dump_logs(self) -> None:
        """Write the generation's log, with SB3's time keys."""
        elapsed = max((time.time_ns() - self.start_time) / 1e9, sys.float_info.epsilon)
        self.logger.record("time/fps", int((self.num_timesteps - self._num_timesteps_at_start) / elapsed))
        self.logger.record("time/time_elapsed", int(elapsed), exclude="tensorboard")
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        self.logger.dump(step=self.num_timesteps)
