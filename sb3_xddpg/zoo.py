"""rl-baselines3-zoo (``rl_zoo3``) integration: importing this module registers the package's algorithms there."""

import inspect
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.type_aliases import MaybeCallback

from sb3_xddpg.aeddpg import AEDDPG
from sb3_xddpg.aetd3 import AETD3
from sb3_xddpg.common.callbacks import EnvStepCallback, as_callback
from sb3_xddpg.common.checks import PULL_TARGETS
from sb3_xddpg.ga import GA
from sb3_xddpg.xddpg import XDDPG
from sb3_xddpg.xtd3 import XTD3

if TYPE_CHECKING:
    import optuna

SelfZooGA = TypeVar("SelfZooGA", bound="ZooGA")

# The YAML files of zoo_configs/: inside the installed package (a wheel ships the repository's zoo_configs/ as
# sb3_xddpg/zoo_configs/), else at the root of the checkout (an editable install).
_PACKAGE = Path(__file__).resolve().parent
CONFIG_DIR = _PACKAGE / "zoo_configs" if (_PACKAGE / "zoo_configs").is_dir() else _PACKAGE.parent / "zoo_configs"


class ZooGA(GA):
    """
    :class:`~sb3_xddpg.GA` as registered in rl_zoo3 (``ga``): the same algorithm and files, its ``learn``'s callbacks
    wrapped in an :class:`EnvStepCallback` so that the zoo's callbacks count environment steps.
    """

    def learn(
        self: SelfZooGA,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "GA",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfZooGA:
        callback = as_callback(callback)
        if callback is not None:
            callback = EnvStepCallback(callback)
        return super().learn(
            total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )


ZOO_ALGOS: dict[str, type[BaseAlgorithm]] = {"xddpg": XDDPG, "aeddpg": AEDDPG, "xtd3": XTD3, "aetd3": AETD3, "ga": ZooGA}
"""The names this package registers in rl_zoo3 and the classes behind them."""

POPULATION_ALGOS = ("xddpg", "xtd3", "ga")
"""The registered algorithms that have a population, hence a champion."""


def constructor_defaults(algorithm_class: type[BaseAlgorithm]) -> dict[str, Any]:
    """
    :param algorithm_class: One of the package's algorithms
    :return: The default of each constructor argument that has one, read from the constructor
    """
    parameters = inspect.signature(algorithm_class.__init__).parameters.values()
    return {p.name: p.default for p in parameters if p.default is not inspect.Parameter.empty}


def around(choices: Sequence[Any], default: Any) -> list[Any]:
    """
    :param choices: The values a categorical search tries beside the default
    :param default: The constructor's default
    :return: ``choices`` with ``default`` among them, in order (so that the default is always a trial's choice)
    """
    return list(choices) if default in choices else sorted([*choices, default])


# Search spaces of the genetic part, each around the constructor's default. Population of 10 and elite fractions of
# 0.1-0.3 are ERL's and CEM-RL's practice; 1 to 5 fitness episodes spans ERL's choices (1 on Swimmer, 3-5 on Hopper)
# up to the paper's 5; mutation strength and rate are searched on a log scale from a tenth of the default to
# MUTATION_SIGMA_SPAN / MUTATION_RATE_SPAN times it.
POPULATION_SIZES = [5, 10, 20]
N_EVAL_EPISODES = (1, 5)
ELITE_FRACTIONS = (0.1, 0.3)
MUTATION_SIGMA_SPAN = (0.1, 3.0)
MUTATION_RATE_SPAN = (0.1, 5.0)
GENERATION_FREQS = [1_000, 2_000, 5_000, 10_000]
GUIDED_FRACTIONS = [0.0, 0.25, 0.5]
# Actor steps per guided row: the default, and ten times it (about 0.4 of a generation's learner updates).
GUIDED_STEPS = [100, 1_000]
GUIDED_STEPS_PER_STEP = [0.0, 0.1, 1.0]
# The pull's and the hard copy's margin, in standard errors of the champion's lead in the duel (pull_target "duel").
PULL_MARGINS = [0.0, 1.0, 2.0]
ELITE_PULLS = [0.0, 0.1, 0.3]
# The hard copy's margin, in units of return (None: off, the default; 0.0: any lead in the duel copies the champion).
COPY_MARGINS = [None, 0.0, 10.0, 50.0]
# Generations without a guided elite before the guided share falls to one probe row (0: a fixed share).
GUIDED_PATIENCES = [0, 3, 10]
PRESCREEN_CANDIDATES = [1, 5, 20]
# Steps of an evaluation episode before the learner's critic finishes it (None: whole episodes).
FITNESS_HORIZONS = [None, 200, 500]


def config_path(algo: str) -> Path:
    """
    :param algo: An algorithm name of the zoo (``xddpg``, ``aeddpg``, ``xtd3``, ``aetd3``, ``ga``, ``ddpg``, ...)
    :return: This package's YAML for it in ``zoo_configs/`` (may not exist: only ours, ``ddpg`` and ``td3`` do)
    """
    return CONFIG_DIR / f"{algo}.yml"


def sample_genetic_params(trial: "optuna.Trial", defaults: dict[str, Any]) -> dict[str, Any]:
    """
    :param trial: The optuna trial
    :param defaults: The constructor's defaults (:func:`constructor_defaults`) of the algorithm sampled
    :return: The GA's arguments, each searched around its default (which every space holds)
    """
    sigma, rate = defaults["mutation_sigma"], defaults["mutation_rate"]
    episodes = defaults["n_eval_episodes"]
    elite = defaults["elite_fraction"]
    return {
        "population_size": trial.suggest_categorical("population_size", around(POPULATION_SIZES, defaults["population_size"])),
        "n_eval_episodes": trial.suggest_int(
            "n_eval_episodes", min(N_EVAL_EPISODES[0], episodes), max(N_EVAL_EPISODES[1], episodes)
        ),
        "elite_fraction": trial.suggest_float(
            "elite_fraction", min(ELITE_FRACTIONS[0], elite), max(ELITE_FRACTIONS[1], elite)
        ),
        "mutation_sigma": trial.suggest_float(
            "mutation_sigma", sigma * MUTATION_SIGMA_SPAN[0], sigma * MUTATION_SIGMA_SPAN[1], log=True
        ),
        # A rate is a probability: at most 1.
        "mutation_rate": trial.suggest_float(
            "mutation_rate", rate * MUTATION_RATE_SPAN[0], min(1.0, rate * MUTATION_RATE_SPAN[1]), log=True
        ),
    }


def sample_ga_params(trial: "optuna.Trial", n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """
    Optuna sampler of the GA's hyperparameters (the zoo's sampler signature), around :class:`~sb3_xddpg.GA`'s defaults.

    :param trial: The optuna trial
    :param n_actions: Dimension of the action space (unused: the GA has no action noise)
    :param n_envs: Number of environments (unused)
    :param additional_args: The zoo's extra arguments (unused)
    :return: Constructor arguments of :class:`~sb3_xddpg.GA`
    """
    return convert_ga_params(sample_genetic_params(trial, constructor_defaults(GA)))


def convert_ga_params(sampled_params: dict[str, Any]) -> dict[str, Any]:
    """
    :param sampled_params: GA parameters as optuna stores them (a trial sampled, or stored for ``--trial-id``)
    :return: Constructor arguments (each sampled under its own name: only the types change)
    """
    params = dict(sampled_params)
    for name in ("population_size", "n_eval_episodes", "generation_freq"):
        if name in params:
            params[name] = int(params[name])
    return params


def _sample_memory_params(trial: "optuna.Trial", defaults: dict[str, Any], genetic: bool) -> dict[str, Any]:
    # AE-DDPG's rho: 0.05-0.25 is the recommended range; 0 (no episodic replay) is kept as the ablation. Each range
    # reaches the constructor's default.
    episodic = defaults["episodic_fraction"]
    params = {"episodic_fraction": trial.suggest_float("episodic_fraction", 0.0, max(0.25, episodic))}
    if genetic:
        params["genetic_fraction"] = trial.suggest_float("genetic_fraction", 0.0, max(0.5, defaults["genetic_fraction"]))
    return params


def _sample_learner_params(
    learner: str, trial: "optuna.Trial", n_actions: int, n_envs: int, additional_args: dict
) -> dict[str, Any]:
    from rl_zoo3.hyperparams_opt import HYPERPARAMS_SAMPLER

    # The zoo's own sampler of the learner, "ddpg" or "td3" (rl_zoo3 maps both to its TD3 sampler), looked up at
    # call time.
    return HYPERPARAMS_SAMPLER[learner](trial, n_actions, n_envs, additional_args)


def _sample_ae_params(
    learner: str, trial: "optuna.Trial", n_actions: int, n_envs: int, additional_args: dict
) -> dict[str, Any]:
    params = _sample_learner_params(learner, trial, n_actions, n_envs, additional_args)
    defaults = constructor_defaults(AEDDPG if learner == "ddpg" else AETD3)
    params.update(_sample_memory_params(trial, defaults, genetic=False))
    return params


def _sample_x_params(
    learner: str, trial: "optuna.Trial", n_actions: int, n_envs: int, additional_args: dict
) -> dict[str, Any]:
    defaults = constructor_defaults(XDDPG if learner == "ddpg" else XTD3)
    params = _sample_learner_params(learner, trial, n_actions, n_envs, additional_args)
    params.update(convert_ga_params(sample_genetic_params(trial, defaults)))
    params["generation_freq"] = trial.suggest_categorical(
        "generation_freq", around(GENERATION_FREQS, defaults["generation_freq"])
    )
    params.update(_sample_memory_params(trial, defaults, genetic=True))
    # The bridges back from the population: critic-guided offspring (CEM-RL's half), critic-screened offspring
    # (PGPS), the pull toward the elite and the hard copy of the champion; and the critic's cheaper fitness (ERL-Re2).
    categorical: dict[str, Sequence[Any]] = {
        "guided_fraction": GUIDED_FRACTIONS,
        "guided_steps": GUIDED_STEPS,
        "guided_steps_per_step": GUIDED_STEPS_PER_STEP,
        "guided_patience": GUIDED_PATIENCES,
        "prescreen_candidates": PRESCREEN_CANDIDATES,
        "elite_pull": ELITE_PULLS,
        "pull_target": list(PULL_TARGETS),
        "copy_margin": COPY_MARGINS,
        "fitness_horizon": FITNESS_HORIZONS,
    }
    for name, choices in categorical.items():
        params[name] = trial.suggest_categorical(name, around(choices, defaults[name]))
    if params["pull_target"] == "duel":  # the only target with a lead in the duel
        params["pull_margin"] = trial.suggest_categorical("pull_margin", around(PULL_MARGINS, defaults["pull_margin"]))
    return params


def sample_aeddpg_params(trial: "optuna.Trial", n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """
    Optuna sampler of AE-DDPG: the zoo's DDPG sampler (its noise, the explorers' base noise) and the episodic fraction.

    :param trial: The optuna trial
    :param n_actions: Dimension of the action space
    :param n_envs: Number of explorers
    :param additional_args: The zoo's extra arguments (HER settings)
    :return: Constructor arguments of :class:`~sb3_xddpg.AEDDPG`
    """
    return _sample_ae_params("ddpg", trial, n_actions, n_envs, additional_args)


def sample_aetd3_params(trial: "optuna.Trial", n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """
    Optuna sampler of AE-TD3: as :func:`sample_aeddpg_params`, with the zoo's TD3 sampler.

    :return: Constructor arguments of :class:`~sb3_xddpg.AETD3`
    """
    return _sample_ae_params("td3", trial, n_actions, n_envs, additional_args)


def sample_xddpg_params(trial: "optuna.Trial", n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """
    Optuna sampler of X-DDPG: the zoo's DDPG sampler, the GA's parameters, ``generation_freq``, the memories, the bridges.

    :param trial: The optuna trial
    :param n_actions: Dimension of the action space
    :param n_envs: Number of explorers
    :param additional_args: The zoo's extra arguments (HER settings)
    :return: Constructor arguments of :class:`~sb3_xddpg.XDDPG`
    """
    return _sample_x_params("ddpg", trial, n_actions, n_envs, additional_args)


def sample_xtd3_params(trial: "optuna.Trial", n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """
    Optuna sampler of X-TD3: as :func:`sample_xddpg_params`, with the zoo's TD3 sampler.

    :return: Constructor arguments of :class:`~sb3_xddpg.XTD3`
    """
    return _sample_x_params("td3", trial, n_actions, n_envs, additional_args)


def convert_aeddpg_params(sampled_params: dict[str, Any]) -> dict[str, Any]:
    """
    :param sampled_params: Parameters of a stored trial of :func:`sample_aeddpg_params` or :func:`sample_aetd3_params`
    :return: Constructor arguments (by the zoo's off-policy converter)
    """
    from rl_zoo3.hyperparams_opt import convert_offpolicy_params

    return convert_offpolicy_params(sampled_params)


def convert_xddpg_params(sampled_params: dict[str, Any]) -> dict[str, Any]:
    """
    :param sampled_params: Parameters of a stored trial of :func:`sample_xddpg_params` or :func:`sample_xtd3_params`
    :return: Constructor arguments (the learner's by the zoo's off-policy converter, the GA's by :func:`convert_ga_params`)
    """
    return convert_ga_params(convert_aeddpg_params(sampled_params))


SAMPLERS = {
    "xddpg": sample_xddpg_params,
    "aeddpg": sample_aeddpg_params,
    "xtd3": sample_xtd3_params,
    "aetd3": sample_aetd3_params,
    "ga": sample_ga_params,
}
CONVERTERS = {
    "xddpg": convert_xddpg_params,
    "aeddpg": convert_aeddpg_params,
    "xtd3": convert_xddpg_params,  # the same conversion: only the learner's sampler differs
    "aetd3": convert_aeddpg_params,
    "ga": convert_ga_params,
}


def register() -> None:
    """
    Add the package's algorithms to rl_zoo3's algorithm, sampler and converter tables, in place; idempotent.

    :raises ImportError: if rl_zoo3 is not installed
    """
    try:
        from rl_zoo3 import hyperparams_opt, utils
    except ImportError as error:
        raise ImportError("The zoo integration needs rl_zoo3: pip install 'sb3-xddpg[zoo]'") from error
    utils.ALGOS.update(ZOO_ALGOS)
    hyperparams_opt.HYPERPARAMS_SAMPLER.update(SAMPLERS)
    hyperparams_opt.HYPERPARAMS_CONVERTER.update(CONVERTERS)


class EnjoyLoader:
    """
    Stands in for a class in rl_zoo3's table during ``enjoy``: its ``load`` gives the model or its champion.

    :param algo_class: The registered class
    :param champion: Whether to return ``model.champion`` instead of the model
    """

    def __init__(self, algo_class: type[BaseAlgorithm], champion: bool) -> None:
        self.algo_class = algo_class
        self.champion = champion
        self.__name__ = algo_class.__name__

    def load(self, path: str, **kwargs: Any) -> Any:
        """
        :param path: The saved model
        :param kwargs: What the zoo passes to ``load`` (seed, device, env, custom_objects, ...)
        :return: The model, or its champion (an SB3 ``Actor`` with ``predict``)
        """
        if issubclass(self.algo_class, AETD3):
            # Watching a policy needs no replay: keep the memories (up to three of buffer_size) from being allocated.
            kwargs.update(buffer_size=1, episodic_buffer_size=1)
            if issubclass(self.algo_class, XTD3):
                kwargs.update(genetic_buffer_size=1)
        model = self.algo_class.load(path, **kwargs)
        if not self.champion:
            return model
        assert isinstance(model, (XTD3, GA)), f"{self.algo_class.__name__} has no population"
        return model.champion


@contextmanager
def enjoy_loader(algo: str, champion: bool) -> Iterator[None]:
    """
    Within this context, rl_zoo3 loads ``algo`` through an :class:`EnjoyLoader` (restored on exit).

    :param algo: A registered algorithm name
    :param champion: Whether the zoo should act with the population's champion
    :raises ValueError: if ``champion`` is asked of an algorithm without a population
    """
    register()
    from rl_zoo3.utils import ALGOS

    if champion and algo not in POPULATION_ALGOS:
        raise ValueError(f"--champion needs an algorithm with a population, one of {list(POPULATION_ALGOS)}; got {algo!r}")
    if algo not in ZOO_ALGOS:
        # Any other zoo algorithm: the zoo's own loading, unchanged.
        yield
        return
    original = ALGOS[algo]
    # rl_zoo3 types ALGOS as classes; enjoy only calls ALGOS[algo].load, which the loader provides.
    ALGOS[algo] = EnjoyLoader(ZOO_ALGOS[algo], champion)  # type: ignore[assignment]
    try:
        yield
    finally:
        ALGOS[algo] = original


register()
