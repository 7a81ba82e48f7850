from collections.abc import Sequence
from typing import Any, TypeVar

import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.td3.policies import TD3Policy

from sb3_xddpg.aeddpg import AEDDPG
from sb3_xddpg.common.checks import MUTATION_SIGMA
from sb3_xddpg.common.docstrings import as_special_case_of
from sb3_xddpg.common.evaluation import EnvFactory
from sb3_xddpg.common.learner import DDPG_SETTINGS, with_one_critic
from sb3_xddpg.xtd3 import XTD3

SelfXDDPG = TypeVar("SelfXDDPG", bound="XDDPG")


@as_special_case_of(XTD3)
class XDDPG(XTD3, AEDDPG):
    """
    Explorative DDPG, from "Gradient Bias to solve the Generalization Limit of Genetic Algorithms through
    hybridization with Reinforcement Learning": :class:`~sb3_xddpg.XTD3` with DDPG's settings fixed, as SB3's ``DDPG``
    fixes them of ``TD3``; a subclass of :class:`~sb3_xddpg.AEDDPG` and of SB3's ``DDPG`` too.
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
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        super().__init__(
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
            population_size=population_size,
            n_eval_episodes=n_eval_episodes,
            elite_fraction=elite_fraction,
            tournament_size=tournament_size,
            crossover_prob=crossover_prob,
            mutation_sigma=mutation_sigma,
            mutation_rate=mutation_rate,
            n_champion_candidates=n_champion_candidates,
            champion_eval_episodes=champion_eval_episodes,
            champion_budget=champion_budget,
            common_random_numbers=common_random_numbers,
            generation_freq=generation_freq,
            generation_freq_bounds=generation_freq_bounds,
            ga_share_bounds=ga_share_bounds,
            genetic_updates_per_step=genetic_updates_per_step,
            genetic_buffer_size=genetic_buffer_size,
            genetic_fraction=genetic_fraction,
            guided_fraction=guided_fraction,
            guided_steps=guided_steps,
            guided_steps_per_step=guided_steps_per_step,
            guided_learning_rate=guided_learning_rate,
            guided_patience=guided_patience,
            elite_pull=elite_pull,
            pull_target=pull_target,
            pull_margin=pull_margin,
            copy_margin=copy_margin,
            prescreen_candidates=prescreen_candidates,
            fitness_horizon=fitness_horizon,
            population_env=population_env,
            evaluator=evaluator,
            n_eval_workers=n_eval_workers,
            eval_timeout=eval_timeout,
            async_generations=async_generations,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=optimize_memory_usage,
            n_steps=n_steps,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            **DDPG_SETTINGS,
            _init_setup_model=False,
        )
        with_one_critic(self.policy_kwargs)
        if _init_setup_model:
            self._setup_model()

    def learn(
        self: SelfXDDPG,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "XDDPG",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfXDDPG:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )
