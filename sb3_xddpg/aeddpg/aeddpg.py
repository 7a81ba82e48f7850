from collections.abc import Sequence
from typing import Any, TypeVar

import torch as th
from stable_baselines3 import DDPG
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.td3.policies import TD3Policy

from sb3_xddpg.aetd3 import AETD3
from sb3_xddpg.common.docstrings import as_special_case_of
from sb3_xddpg.common.learner import DDPG_SETTINGS, with_one_critic

SelfAEDDPG = TypeVar("SelfAEDDPG", bound="AEDDPG")


@as_special_case_of(AETD3)
class AEDDPG(AETD3, DDPG):
    """
    AE-DDPG-style distributed exploration on top of SB3's DDPG (Zhang et al., 2019): :class:`~sb3_xddpg.AETD3` with
    DDPG's settings fixed, as SB3's ``DDPG`` fixes them of ``TD3``; a subclass of SB3's ``DDPG`` too.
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
        self: SelfAEDDPG,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "AEDDPG",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfAEDDPG:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )
