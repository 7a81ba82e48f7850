from collections.abc import Mapping, Sequence
from typing import Any, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import TD3, HerReplayBuffer
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.td3.policies import TD3Policy

from sb3_xddpg.common.buffers import DictSplitReplayBuffer, SplitReplayBuffer, memory_settings
from sb3_xddpg.common.checks import check_box_action_space, check_float, check_int
from sb3_xddpg.common.loading import CheckedLoadMixin
from sb3_xddpg.common.noise import ExplorerActionNoise, RandomWalkActionNoise, default_explorer_noise_scales
from sb3_xddpg.common.persistence import AtomicSaveMixin

SelfAETD3 = TypeVar("SelfAETD3", bound="AETD3")

# Keys of the SplitReplayBuffer that the AE learners and the hybrids set from their own constructor arguments.
MEMORY_ARGUMENTS = (
    "genetic_buffer_size",
    "genetic_fraction",
    "episodic_buffer_size",
    "episodic_fraction",
    "episodic_return_quantile",
)


def check_learner_args(args: Mapping[str, Any]) -> None:
    """
    Validate what the AE learners (and the hybrids) require of SB3's off-policy arguments.

    :param args: Their values by name (the constructor's ``locals()``, or ``vars(model)``)
    :raises ValueError: naming the offending parameter and what is allowed
    """
    check_int("buffer_size", args["buffer_size"], low=1)
    check_int("batch_size", args["batch_size"], low=1)
    check_int("learning_starts", args["learning_starts"], low=0)
    replay_buffer_class = args["replay_buffer_class"]
    if isinstance(replay_buffer_class, type) and issubclass(replay_buffer_class, HerReplayBuffer):
        raise ValueError(
            "replay_buffer_class=HerReplayBuffer is not supported: the replay of the AE learners and the hybrids is a "
            "SplitReplayBuffer (explorer, episodic and genetic memories), and none of its memories relabels goals. "
            "For goal-conditioned tasks use SB3's DDPG or TD3 with HerReplayBuffer"
        )
    if replay_buffer_class is not None and not (
        isinstance(replay_buffer_class, type) and issubclass(replay_buffer_class, SplitReplayBuffer)
    ):
        name = replay_buffer_class.__name__ if isinstance(replay_buffer_class, type) else repr(replay_buffer_class)
        raise ValueError(f"replay_buffer_class must be SplitReplayBuffer or a subclass, got {name}")
    n_steps = args["n_steps"]
    if isinstance(n_steps, bool) or n_steps != 1:
        raise ValueError(f"n_steps must be 1 (SplitReplayBuffer stores one-step transitions), got {n_steps!r}")


class AETD3(AtomicSaveMixin, CheckedLoadMixin, TD3):
    """
    AE-TD3: AE-DDPG's distributed exploration and episodic memory (Zhang et al., 2019) on SB3's TD3, with TD3's own
    arguments and defaults; :class:`~sb3_xddpg.AEDDPG` is its DDPG case.

    Every env of the VecEnv is an explorer acting with the current actor plus its own scaled copy of
    ``action_noise``; an episodic memory of the explorers' high-return episodes feeds part of every batch
    (:class:`~sb3_xddpg.SplitReplayBuffer`).

    :param policy: The policy model to use (MlpPolicy, CnnPolicy, ...)
    :param env: The environment to learn from (if registered in Gym, can be str)
    :param learning_rate: learning rate for adam optimizer, constant or a function of the remaining progress
    :param buffer_size: size of the explorer memory
    :param learning_starts: how many steps of the model to collect transitions for before learning starts
    :param batch_size: Minibatch size for each gradient update
    :param tau: the soft update coefficient ("Polyak update", between 0 and 1)
    :param gamma: the discount factor
    :param train_freq: Update the model every ``train_freq`` steps (int or tuple ``(n, "step")``)
    :param gradient_steps: How many gradient steps to do after each rollout (-1: one per explorer transition)
    :param action_noise: Base noise of the explorers (None: ``RandomWalkActionNoise(sigma=0.02, bound=0.3)``; an
        ``ExplorerActionNoise`` is taken as it is, without ``explorer_noise_scales``)
    :param explorer_noise_scales: Multiplier of each explorer's noise, one per env (>= 0; None: from 0.5 to 2)
    :param episodic_buffer_size: Capacity of the episodic memory (0 disables it)
    :param episodic_fraction: Fraction of each batch from the episodic memory (AE-DDPG's rho), in [0, 1]
    :param episodic_return_quantile: Quantile of recent explorer returns an episode must reach to be kept, in [0, 1]
    :param replay_buffer_class: :class:`SplitReplayBuffer` or a subclass (None: it, or ``DictSplitReplayBuffer``)
    :param replay_buffer_kwargs: Other keyword arguments of the replay buffer (not the memory settings above)
    :param optimize_memory_usage: Not supported by SplitReplayBuffer (must be False)
    :param n_steps: Must be 1 (SplitReplayBuffer stores one-step transitions)
    :param policy_delay: The actor and the target networks are updated once every ``policy_delay`` critic updates
    :param target_policy_noise: Standard deviation of the Gaussian noise added to the target policy's actions
    :param target_noise_clip: Limit of the absolute value of that noise (0: no smoothing, as DDPG)
    :param stats_window_size: Window size for the rollout logging, in episodes (SB3's)
    :param tensorboard_log: the log location for tensorboard (if None, no logging)
    :param policy_kwargs: additional arguments to be passed to the policy on creation (``n_critics``: TD3's 2, DDPG's 1)
    :param verbose: Verbosity level: 0 for no output, 1 for info messages, 2 for debug messages
    :param seed: Seed for the pseudo random generators
    :param device: Device (cpu, cuda, ...) on which the code should be run
    :param _init_setup_model: Whether or not to build the network at the creation of the instance
    """

    replay_buffer: SplitReplayBuffer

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
        check_learner_args(locals())  # and again in _setup_model, for load()
        # The memory sizes, fractions and quantile are the buffer's to check, when _setup_model builds it.
        self._check_buffer_kwargs(replay_buffer_kwargs)
        env = check_box_action_space(env, verbose)
        # TD3's constructor by name: in AEDDPG's MRO the next class is SB3's DDPG, whose constructor takes none of
        # TD3's own arguments (AEDDPG passes DDPG's settings here instead).
        TD3.__init__(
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
            replay_buffer_class=replay_buffer_class,  # None: chosen in _setup_model, once the spaces are known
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
        if isinstance(action_noise, ExplorerActionNoise) and explorer_noise_scales is None:
            # Noise already made per explorer: its scales are the setting, checked and saved as such.
            if action_noise.n_envs != getattr(self, "n_envs", action_noise.n_envs):
                raise ValueError(
                    f"action_noise is an ExplorerActionNoise with {action_noise.n_envs} scales {action_noise.scales}, "
                    f"but the env has {self.n_envs} envs: give it one scale per env, or pass its base noise as "
                    "action_noise and the scales as explorer_noise_scales"
                )
            explorer_noise_scales = action_noise.scales
        self.explorer_noise_scales = explorer_noise_scales
        self._check_explorer_noise()
        self.episodic_buffer_size = episodic_buffer_size
        self.episodic_fraction = episodic_fraction
        self.episodic_return_quantile = episodic_return_quantile
        if _init_setup_model:
            self._setup_model()

    @staticmethod
    def _check_buffer_kwargs(replay_buffer_kwargs: dict[str, Any] | None) -> None:
        """Refuse the memory settings in ``replay_buffer_kwargs`` (at construction; ``_setup_model`` puts them there)."""
        duplicated = sorted(set(replay_buffer_kwargs or {}) & set(MEMORY_ARGUMENTS))
        if duplicated:
            raise ValueError(
                f"{duplicated} are constructor arguments of the algorithm; pass them there, not in replay_buffer_kwargs"
            )

    def _memory_kwargs(self) -> dict[str, Any]:
        """:return: The SplitReplayBuffer arguments that come from the constructor."""
        return dict(
            genetic_buffer_size=0,
            genetic_fraction=0.0,
            episodic_buffer_size=self.episodic_buffer_size,
            episodic_fraction=self.episodic_fraction,
            episodic_return_quantile=self.episodic_return_quantile,
        )

    def _check_explorer_noise(self) -> None:
        """Check ``explorer_noise_scales`` against the number of explorers, at construction and at ``load``."""
        scales = self.explorer_noise_scales
        if scales is None:
            return
        if isinstance(scales, str | bytes) or not hasattr(scales, "__len__"):
            raise ValueError(f"explorer_noise_scales must be a sequence of numbers >= 0, or None; got {scales!r}")
        n_envs = getattr(self, "n_envs", None)  # None: no env yet, any number of scales
        if n_envs is not None and len(scales) != n_envs:
            raise ValueError(
                f"explorer_noise_scales must hold one scale (>= 0) per explorer, {n_envs} for this env's {n_envs} "
                f"envs, or be None (scales spread from 0.5 to 2); got {list(scales)} (to load a model saved with "
                f"{len(scales)} envs on these {n_envs}, pass new scales: {type(self).__name__}.load(path, env, "
                "explorer_noise_scales=[...] or None))"
            )
        for i, scale in enumerate(scales):
            check_float(f"explorer_noise_scales[{i}]", scale, low=0.0)
        self.explorer_noise_scales = [float(scale) for scale in scales]

    def _setup_model(self) -> None:
        # Again, as the constructor checks them, for what load() restored or was given (keywords, custom_objects).
        check_learner_args(vars(self))
        self._check_explorer_noise()
        if self.replay_buffer_class is None:
            dict_space = isinstance(self.observation_space, spaces.Dict)
            self.replay_buffer_class = DictSplitReplayBuffer if dict_space else SplitReplayBuffer
        self.replay_buffer_kwargs.update(self._memory_kwargs())
        super()._setup_model()

    def _explorer_noise(self) -> ExplorerActionNoise:
        """:return: ``action_noise`` as one copy per explorer, scaled by ``explorer_noise_scales`` (kept if it is one)"""
        assert self.env is not None, "You must set the environment before calling learn()"
        self._check_explorer_noise()
        n_explorers = self.env.num_envs
        scales = self.explorer_noise_scales
        if scales is None:
            scales = default_explorer_noise_scales(n_explorers)
        noise = self.action_noise
        if isinstance(noise, ExplorerActionNoise):
            if noise.n_envs == n_explorers and noise.scales == scales:
                return noise
            noise = noise.unscaled_noise  # the env or the scales changed: rebuild from the base noise
        if noise is None:
            shape = self.action_space.shape  # the noise is added to actions in the space's shape
            assert shape is not None  # a Box (check_box_action_space)
            noise = RandomWalkActionNoise(np.zeros(shape), np.full(shape, 0.02), bound=0.3)
        return ExplorerActionNoise(noise, scales)

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> tuple[int, BaseCallback]:
        assert self.env is not None, "You must set the environment before calling learn()"
        noise = self.action_noise = self._explorer_noise()
        if reset_num_timesteps or self._last_obs is None:
            # SB3 resets the envs: the episodes the episodic memory was following end here, unfinished.
            self.replay_buffer.drop_open_episodes()
        else:
            self.action_noise = None  # the episodes go on, and their noise walks with them: SB3 would reset it
        try:
            return super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        finally:
            self.action_noise = noise

    def load_replay_buffer(self, path: Any, truncate_last_traj: bool = True) -> None:
        """
        SB3's ``load_replay_buffer``, refusing (the model keeps its own) a buffer of other memory settings.

        :param path: Path to the pickled replay buffer
        :param truncate_last_traj: See SB3 (HER only)
        :raises ValueError: if the loaded buffer is not a SplitReplayBuffer with the model's memory settings
        """
        current = self.replay_buffer
        super().load_replay_buffer(path, truncate_last_traj)
        loaded, self.replay_buffer = self.replay_buffer, current
        found = loaded.memory_settings() if isinstance(loaded, SplitReplayBuffer) else type(loaded).__name__
        wanted = memory_settings(**self._memory_kwargs())
        if found != wanted:
            raise ValueError(
                f"The replay buffer in {path} does not have this model's memory settings: it has {found}, the model "
                f"{wanted}. The model keeps its own buffer; build it with the buffer's settings to use it"
            )
        self.replay_buffer = loaded

    def _record_memory_sizes(self) -> None:
        for name, size in self.replay_buffer.memory_sizes().items():
            self.logger.record(f"memory/{name}_size", size)
        self.logger.record("memory/non_finite_dropped", sum(self.replay_buffer.n_non_finite.values()))

    def dump_logs(self) -> None:
        self._record_memory_sizes()
        super().dump_logs()

    def learn(
        self: SelfAETD3,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "AETD3",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfAETD3:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )
