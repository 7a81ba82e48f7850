"""The environments a population is evaluated in, seen exactly as the learner sees its own."""

import copy
import dataclasses
import functools
import io
from collections.abc import Callable
from typing import Any

import cloudpickle
import gymnasium as gym
import numpy as np
from gymnasium.wrappers import NormalizeObservation, NormalizeReward
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import (
    DummyVecEnv,
    VecCheckNan,
    VecEnv,
    VecEnvWrapper,
    VecExtractDictObs,
    VecFrameStack,
    VecMonitor,
    VecNormalize,
    VecTransposeImage,
    VecVideoRecorder,
)

from sb3_xddpg.common.notices import warn

EnvFactory = Callable[[], gym.Env]

# VecEnv wrappers that leave observations as they are: the population's envs do without them.
OBSERVATION_NEUTRAL_WRAPPERS = (VecMonitor, VecCheckNan, VecVideoRecorder)

# A VecEnv wrapper to rebuild around each population env: its class and keyword arguments (picklable).
WrapperSpec = tuple[type[VecEnvWrapper], dict[str, Any]]

# Gymnasium wrappers whose state outlives the episode, and what they normalize: every population env would update
# its own copy of their statistics, away from the learner's.
RUNNING_STATISTICS_WRAPPERS: dict[type[gym.Wrapper], str] = {
    NormalizeObservation: "observations",
    NormalizeReward: "rewards",
}


def population_env_factory(population_env: str | EnvFactory | None, training_env: VecEnv | None) -> EnvFactory:
    """
    How to build the environments the population is evaluated in.

    :param population_env: An env id, a function returning a new env, or None for copies of the training env
    :param training_env: The algorithm's VecEnv, whose observation wrappers every population env gets (None: none)
    :return: A function returning a new environment (picklable by cloudpickle, for worker evaluators)
    :raises ValueError: if ``population_env`` is none of the above, or the training env cannot be reproduced
    """
    if isinstance(population_env, str):
        base: EnvFactory = functools.partial(gym.make, population_env)
    elif population_env is not None:
        if not callable(population_env):
            raise ValueError(f"population_env must be an env id, a callable returning an env, or None; got {population_env!r}")
        base = population_env
    elif training_env is None:
        raise ValueError("population_env is None and there is no training env to copy: pass population_env or set an env")
    else:
        base = copy_env_factory(training_env)
    wrappers = observation_wrappers(training_env) if training_env is not None else ()
    return functools.partial(VecWrappedEnv, base, wrappers) if wrappers else base


def running_statistics_wrappers(env: gym.Env | VecEnv) -> list[type[gym.Wrapper]]:
    """
    :param env: A gymnasium env (its wrapper chain, into a :class:`VecWrappedEnv`'s VecEnv) or a VecEnv (each env)
    :return: The classes of :data:`RUNNING_STATISTICS_WRAPPERS` that wrap it (or any of its envs)
    """
    if isinstance(env, VecEnv):
        return [wrapper for wrapper in RUNNING_STATISTICS_WRAPPERS if any(env.env_is_wrapped(wrapper))]
    found = []
    while isinstance(env, gym.Wrapper):
        found += [wrapper for wrapper in RUNNING_STATISTICS_WRAPPERS if isinstance(env, wrapper)]
        env = env.env
    if isinstance(env, VecWrappedEnv):
        found += running_statistics_wrappers(env.venv)
    return list(dict.fromkeys(found))


def check_no_running_statistics(env: gym.Env | VecEnv, source: str) -> None:
    """
    Refuse an env in a gymnasium wrapper that keeps running statistics across episodes.

    :param env: The training env or a population env (see :func:`running_statistics_wrappers`)
    :param source: What ``env`` is, as the error names it (e.g. ``"The training env"``)
    :raises ValueError: naming the wrapper and the fix, SB3's ``VecNormalize``
    """
    for wrapper in running_statistics_wrappers(env):
        normalized = RUNNING_STATISTICS_WRAPPERS[wrapper]
        keyword = "norm_reward=False" if normalized == "observations" else "norm_obs=False"
        raise ValueError(
            f"{source} is wrapped in gymnasium.wrappers.{wrapper.__name__}, which keeps running statistics across "
            f"episodes: every population env would update its own copy of them, so the population would be "
            f"evaluated on {normalized} normalized unlike the learner's. Remove it and wrap the VecEnv in "
            f"stable_baselines3.common.vec_env.VecNormalize instead (e.g. VecNormalize(DummyVecEnv([make_env]), "
            f"{keyword})): the population is evaluated with the learner's statistics, frozen"
        )


def checked_population_env_factory(
    population_env: str | EnvFactory | None,
    training_env: VecEnv | None,
    observation_space: gym.Space,
    action_space: gym.Space,
) -> EnvFactory:
    """
    :param population_env: What the algorithm was given (see :func:`population_env_factory`)
    :param training_env: The algorithm's training env, or None
    :param observation_space: The algorithm's observation space
    :param action_space: The algorithm's action space
    :return: How to make the population's envs (:func:`population_env_factory`), checked on one it made
    :raises ValueError: if they cannot be made, their spaces differ, or they keep running statistics
    """
    source = "copies of the training env" if population_env is None else f"population_env={population_env!r}"
    if training_env is not None:
        check_no_running_statistics(training_env, "The training env")
    env_fn = population_env_factory(population_env, training_env)
    env = env_fn()
    try:
        check_no_running_statistics(env, f"The population's env ({source})")
        spaces = {"observation": (env.observation_space, observation_space)}
        spaces["action"] = (env.action_space, action_space)
    finally:
        env.close()
    for name, (theirs, ours) in spaces.items():
        if theirs != ours:
            raise ValueError(
                f"The population's envs ({source}) have the {name} space {theirs}, but the model's {name} space "
                f"is {ours}: the population must be evaluated in the env it learns in"
            )
    return env_fn


class _MonitorlessPickler(cloudpickle.CloudPickler):
    """Pickles an env with every SB3 ``Monitor`` in its wrapper chain replaced by the env it wraps."""

    def reducer_override(self, obj: Any) -> Any:
        if isinstance(obj, Monitor):
            return _same, (obj.env,)
        return super().reducer_override(obj)


def _same(env: gym.Env) -> gym.Env:
    return env


def _load_copy(blob: bytes) -> gym.Env:
    return cloudpickle.loads(blob)


def _monitorless_copy(env: gym.Env) -> gym.Env:
    """:return: A deep copy of ``env`` without the SB3 ``Monitor``s of its wrapper chain (classes and functions shared)"""
    monitors = []
    wrapper = env
    while isinstance(wrapper, gym.Wrapper):
        if isinstance(wrapper, Monitor):
            monitors.append(wrapper)
        wrapper = wrapper.env
    memo: dict[int, Any] = {}
    for monitor in reversed(monitors):  # innermost first: an outer Monitor's copy finds the inner one's in memo
        memo[id(monitor)] = copy.deepcopy(monitor.env, memo)
    return copy.deepcopy(env, memo)


class EnvCopies:
    """
    Returns copies of one env: deep copies in this process, unpickled copies in a process it is pickled to.

    :param env: The env to copy (a copy of its own, which the copies are made of)
    :param blob: The same env pickled by cloudpickle, for the processes this factory is sent to
    """

    def __init__(self, env: gym.Env, blob: bytes) -> None:
        self.env = env
        self.blob = blob

    def __call__(self) -> gym.Env:
        """:return: A new copy of the env"""
        # deepcopy shares classes and functions; a by-value pickle unpickled here would overwrite the user's classes.
        return copy.deepcopy(self.env)

    def __reduce__(self) -> tuple[Any, ...]:
        return functools.partial, (_load_copy, self.blob)


def copy_env_factory(training_env: VecEnv) -> EnvFactory:
    """
    Copies of the training env's first env, without SB3's ``Monitor``, or envs rebuilt from its registered spec.

    :param training_env: The algorithm's VecEnv
    :return: A function returning a new copy
    :raises ValueError: if the env can be neither copied nor rebuilt, saying how to pass ``population_env``
    """
    inner = training_env.unwrapped
    reason = f"its envs live in other processes ({type(inner).__name__})"
    if isinstance(inner, DummyVecEnv):
        buffer = io.BytesIO()
        try:
            _MonitorlessPickler(buffer).dump(inner.envs[0])
        except Exception as error:  # what cannot be pickled fails in many ways
            reason = f"it cannot be pickled ({type(error).__name__}: {error})"
        else:
            try:
                return EnvCopies(_monitorless_copy(inner.envs[0]), buffer.getvalue())
            except Exception as error:  # and so does what cannot be deep-copied
                reason = f"it cannot be deep-copied ({type(error).__name__}: {error})"
    spec = training_env.get_attr("spec", [0])[0]
    if spec is None:
        raise ValueError(
            f"population_env is None, and the training env can be neither copied, since {reason}, nor rebuilt, "
            "since it has no registered spec: pass population_env=<env id, or a function returning a new "
            "gymnasium.Env like the training env's first env>"
        )
    if isinstance(inner, DummyVecEnv):
        warn(
            f"The training env cannot be copied for the population, since {reason}: the population envs are rebuilt "
            f"from its spec ({spec.id}), with the wrappers gym.make applies; pass population_env to choose them"
        )
    wrappers = tuple(w for w in spec.additional_wrappers if w.kwargs is not None)
    kwargs = dict(spec.kwargs)
    if "render_mode" in kwargs:
        kwargs["render_mode"] = None  # evaluation never renders
    return functools.partial(gym.make, dataclasses.replace(spec, additional_wrappers=wrappers, kwargs=kwargs))


def observation_wrappers(training_env: VecEnv) -> tuple[WrapperSpec, ...]:
    """
    The training env's VecEnv wrappers that change observations, to rebuild around each population env.

    :param training_env: The algorithm's VecEnv
    :return: The wrappers to rebuild, innermost first
    :raises ValueError: for a wrapper that cannot be reproduced, or one above a ``VecNormalize`` of observations
    """
    chain = []
    venv: VecEnv = training_env
    while isinstance(venv, VecEnvWrapper):
        chain.append(venv)
        venv = venv.venv
    specs: list[WrapperSpec] = []
    normalizer: VecNormalize | None = None
    for wrapper in reversed(chain):
        name = type(wrapper).__name__
        if isinstance(wrapper, VecNormalize):
            normalizer = wrapper if wrapper.norm_obs else None
            continue
        if isinstance(wrapper, OBSERVATION_NEUTRAL_WRAPPERS):
            continue
        if isinstance(wrapper, VecTransposeImage):
            spec: WrapperSpec = (VecTransposeImage, dict(skip=wrapper.skip))
        elif isinstance(wrapper, VecFrameStack):
            spec = (VecFrameStack, dict(n_stack=wrapper.stacked_obs.n_stack, channels_order=_channels_order(wrapper)))
        elif isinstance(wrapper, VecExtractDictObs):
            spec = (VecExtractDictObs, dict(key=wrapper.key))
        elif wrapper.observation_space == wrapper.venv.observation_space:
            warn(
                f"The training env's {name} keeps the observation space: the population's envs do without it, "
                "assuming it leaves observations unchanged"
            )
            continue
        else:
            raise ValueError(
                f"The training env is wrapped in {name}, which changes observations in a way the population "
                "evaluation cannot reproduce: apply it as a gymnasium wrapper of the env instead (the population "
                "envs are copies of it), or pass population_env with envs whose observations are the learner's"
            )
        if normalizer is not None:
            raise ValueError(
                f"The training env's {name} wraps a VecNormalize that normalizes observations: the population "
                f"evaluation normalizes last, so wrap {name} inside VecNormalize (VecNormalize({name}(venv)))"
            )
        specs.append(spec)
    return tuple(specs)


def _channels_order(wrapper: VecFrameStack) -> str | dict[str, str] | None:
    stacked = wrapper.stacked_obs
    if hasattr(stacked, "sub_stacked_observations"):
        return {key: "first" if sub.channels_first else "last" for key, sub in stacked.sub_stacked_observations.items()}
    return "first" if stacked.channels_first else "last"


class VecWrappedEnv(gym.Env):
    """
    One environment seen through VecEnv wrappers, as a gymnasium env (an ended episode's last observation).

    :param env_fn: Returns the env to wrap
    :param wrappers: VecEnv wrappers to apply, innermost first (see :func:`observation_wrappers`)
    """

    def __init__(self, env_fn: EnvFactory, wrappers: tuple[WrapperSpec, ...]) -> None:
        venv: VecEnv = DummyVecEnv([env_fn])
        for wrapper_class, kwargs in wrappers:
            venv = wrapper_class(venv, **kwargs)
        self.venv = venv
        self.observation_space = venv.observation_space
        self.action_space = venv.action_space

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        """
        :param seed: Seed of the wrapped env's reset (None: not reseeded)
        :param options: Options of the wrapped env's reset
        :return: The first observation, as the wrappers make it, and an empty info
        """
        if seed is not None:
            self.venv.seed(seed)
        if options is not None:
            self.venv.set_options(options)
        return _first(self.venv.reset()), {}

    def step(self, action: np.ndarray) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """
        :param action: One action, in the action space's shape
        :return: Observation (the episode's last one when it ends), reward, terminated, truncated, info
        """
        observations, rewards, dones, infos = self.venv.step(np.asarray(action)[None])
        info = infos[0]
        if not dones[0]:
            return _first(observations), float(rewards[0]), False, False, info
        truncated = bool(info.get("TimeLimit.truncated", False))
        return info["terminal_observation"], float(rewards[0]), not truncated, truncated, info

    def close(self) -> None:
        self.venv.close()


def _first(observations: Any) -> Any:
    """:return: The first env's observation of a VecEnv's batch (a dict of them for Dict spaces)"""
    if isinstance(observations, dict):
        return {key: value[0] for key, value in observations.items()}
    return observations[0]
