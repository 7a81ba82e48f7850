"""
The Generalization Limit study: GA, X-DDPG, AE-DDPG, SB3's DDPG and sb3-contrib's ARS (and, when asked for, their
TD3 counterparts: X-TD3, AE-TD3 and SB3's TD3) trained on one env with the same budget of environment steps (every
step counted, GA evaluations included), with learning curves, fitness distributions and a final 50-episode estimate
of each run's champion / agent, written as the runs go.

Layout of the results folder: ``<out>/<env label>/<algorithm>/seed_<seed>/`` holds ``config.json``,
``curve.csv`` (:class:`~sb3_xddpg.study.callbacks.LearningCurveCallback`), ``distributions.csv`` and
``generations.csv`` (GA / X-DDPG, :class:`~sb3_xddpg.study.callbacks.FitnessDistributionCallback`) and, once the
run is complete, ``final.json``. A run whose ``final.json`` exists is skipped. A run in progress writes a
checkpoint every ``checkpoint_freq`` env steps into its ``checkpoint/`` subfolder
(:mod:`~sb3_xddpg.study.checkpoint`, ignored by git, deleted once the run is complete), so an interrupted study
resumes by running the same command again: each unfinished run continues from its last checkpoint (or restarts
if it has none).
"""

import dataclasses
import json
import os
import shutil
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch as th
from sb3_contrib import ARS
from stable_baselines3 import DDPG, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.noise import NormalActionNoise

from sb3_xddpg import AEDDPG, AETD3, GA, XDDPG, XTD3
from sb3_xddpg.common.checks import check_int
from sb3_xddpg.common.evolution import EvolutionMixin
from sb3_xddpg.study.callbacks import FitnessDistributionCallback, LearningCurveCallback, StudyClock
from sb3_xddpg.study.checkpoint import CheckpointCallback, CheckpointState, RunCheckpoint, global_rng_state
from sb3_xddpg.study.distribution import FitnessDistribution, estimate_fitness_distribution, learner_actor

PAPER_ALGORITHMS = ("GA", "XDDPG", "AEDDPG", "DDPG", "ARS")
"""The paper's algorithms: a study's default."""
ALGORITHMS = (*PAPER_ALGORITHMS, "XTD3", "AETD3", "TD3")
"""Every algorithm a study can run: the paper's and the TD3 counterparts of its gradient methods."""
HYBRIDS = ("XDDPG", "XTD3")
"""The GA + learner hybrids: the population's settings, several explorers and ``generation_freq``."""
EXPLORER_LEARNERS = ("AEDDPG", "AETD3")
"""The AE learners alone: several explorers."""
PLAIN_LEARNERS = ("DDPG", "TD3")
"""SB3's learners, with Gaussian action noise."""


@dataclass
class StudyConfig:
    """
    Settings of a study on one environment.

    :param env_id: Gymnasium env id
    :param budget: Environment steps per run (``learn(budget)``; all steps counted)
    :param seeds: One run per seed and algorithm
    :param algorithms: Subset of :data:`ALGORITHMS` (default: :data:`PAPER_ALGORITHMS`)
    :param out: Results folder
    :param label: Name of the env's folder (default: the env id, with the gamma when it is not 0.99)
    :param net_arch: Hidden layers of every actor and critic (the paper: DDPG's [400, 300])
    :param gamma: Discount factor of the gradient methods
    :param population_size: GA / X-DDPG population size (X-TD3's too; what says X-DDPG below holds for X-TD3, and
        what says AE-DDPG or DDPG for AE-TD3 or TD3)
    :param n_eval_episodes: Episodes per scalar fitness (the paper: 5)
    :param generation_freq: X-DDPG explorer steps between generations
    :param genetic_updates_per_step: X-DDPG gradient steps per environment step of a generation
    :param n_champion_candidates: GA / X-DDPG individuals per generation that challenge the champion
    :param champion_eval_episodes: GA / X-DDPG held-out episodes per challenger (0: best scalar fitness ever)
    :param common_random_numbers: Whether GA / X-DDPG individuals of a generation play the same start states
        (None: each algorithm's default, True for GA and False for X-DDPG)
    :param n_explorers: Explorers (envs) of AE-DDPG and X-DDPG
    :param learning_starts: Steps before the gradient methods learn
    :param batch_size: Minibatch size of the gradient methods
    :param buffer_size: Replay capacity of the gradient methods
    :param ddpg_noise: Std of the Gaussian action noise of SB3's DDPG and TD3 (as in rl-baselines3-zoo)
    :param ars_n_delta: ARS perturbations per update
    :param ars_delta_std: ARS perturbation std
    :param ars_learning_rate: ARS step size
    :param evaluator: Population evaluator of GA / X-DDPG (``"in_process"`` keeps each run on one core, so
        that two runs side by side on two cores do not compete with worker processes)
    :param eval_freq: Env steps between two learning-curve evaluations
    :param n_curve_episodes: Episodes per learning-curve evaluation
    :param n_distribution_episodes: Episodes per fitness distribution (the paper: 50)
    :param checkpoint_freq: Env steps between two checkpoints of a run in progress (0: none, an interrupted run
        restarts)
    :param algorithm_kwargs: Further constructor arguments per algorithm name (``{"XDDPG": {"mutation_sigma":
        0.1}}``), over those above
    :param verbose: 1 prints progress lines
    """

    env_id: str
    budget: int
    seeds: list[int]
    algorithms: list[str] = field(default_factory=lambda: list(PAPER_ALGORITHMS))
    out: str = "study_results"
    label: str | None = None
    net_arch: list[int] = field(default_factory=lambda: [400, 300])
    gamma: float = 0.99
    population_size: int = 10
    n_eval_episodes: int = 5
    generation_freq: int = 5_000
    genetic_updates_per_step: float = 0.0
    n_champion_candidates: int = 2
    champion_eval_episodes: int = 3
    common_random_numbers: bool | None = None
    n_explorers: int = 4
    learning_starts: int = 1_000
    batch_size: int = 256
    buffer_size: int = 1_000_000
    ddpg_noise: float = 0.1
    ars_n_delta: int = 8
    ars_delta_std: float = 0.05
    ars_learning_rate: float = 0.02
    evaluator: str = "in_process"
    eval_freq: int = 5_000
    n_curve_episodes: int = 5
    n_distribution_episodes: int = 50
    checkpoint_freq: int = 50_000
    algorithm_kwargs: dict[str, dict[str, Any]] = field(default_factory=dict)
    verbose: int = 1

    def __post_init__(self) -> None:
        unknown = set(self.algorithms) - set(ALGORITHMS)
        if unknown:
            raise ValueError(f"Unknown algorithms {sorted(unknown)}; choose from {ALGORITHMS}")
        if self.budget < 1:
            raise ValueError(f"budget must be >= 1, got {self.budget}")
        if not self.seeds:
            raise ValueError("seeds must hold at least one seed")
        unknown = set(self.algorithm_kwargs) - set(ALGORITHMS)
        if unknown:
            raise ValueError(f"algorithm_kwargs names unknown algorithms {sorted(unknown)}; choose from {ALGORITHMS}")
        if self.checkpoint_freq < 0:
            raise ValueError(f"checkpoint_freq must be >= 0 (0: no checkpoints), got {self.checkpoint_freq}")
        if not isinstance(self.net_arch, list | tuple):
            raise ValueError(f"net_arch must be a list of hidden layer sizes (positive integers), got {self.net_arch!r}")
        for i, size in enumerate(self.net_arch):
            check_int(f"net_arch[{i}] (a hidden layer size)", size, low=1)

    @property
    def env_label(self) -> str:
        if self.label:
            return self.label
        return self.env_id if self.gamma == 0.99 else f"{self.env_id}_gamma{self.gamma:g}"

    def run_dir(self, algorithm: str, seed: int) -> str:
        return os.path.join(self.out, self.env_label, algorithm, f"seed_{seed}")


MODEL_CLASSES: dict[str, type[BaseAlgorithm]] = dict(
    GA=GA, XDDPG=XDDPG, AEDDPG=AEDDPG, DDPG=DDPG, ARS=ARS, XTD3=XTD3, AETD3=AETD3, TD3=TD3
)


def make_env(config: StudyConfig, algorithm: str, seed: int) -> Any:
    """
    :param config: The study settings
    :param algorithm: One of :data:`ALGORITHMS`
    :param seed: Seed of the env's episodes
    :return: The training env of ``algorithm``: ``n_explorers`` envs for the AE learners and the hybrids (stepped one
        after the other, DummyVecEnv: the study's processes are one core each), one env for the others
    """
    n_envs = config.n_explorers if algorithm in HYBRIDS + EXPLORER_LEARNERS else 1
    return make_vec_env(config.env_id, n_envs=n_envs, seed=seed)


def make_model(config: StudyConfig, algorithm: str, seed: int) -> BaseAlgorithm:
    """
    :param config: The study settings
    :param algorithm: One of :data:`ALGORITHMS`
    :param seed: Seed of the run
    :return: The untrained model, single-threaded
    """
    if algorithm not in MODEL_CLASSES:
        raise ValueError(f"Unknown algorithm {algorithm!r}; choose from {ALGORITHMS}")
    policy_kwargs = dict(net_arch=list(config.net_arch))
    gradient: dict[str, Any] = dict(
        gamma=config.gamma,
        learning_starts=config.learning_starts,
        batch_size=config.batch_size,
        buffer_size=config.buffer_size,
        policy_kwargs=policy_kwargs,
        seed=seed,
        device="cpu",
    )
    genetic: dict[str, Any] = dict(
        population_size=config.population_size,
        n_eval_episodes=config.n_eval_episodes,
        n_champion_candidates=config.n_champion_candidates,
        champion_eval_episodes=config.champion_eval_episodes,
        evaluator=config.evaluator,
    )
    if config.common_random_numbers is not None:
        genetic["common_random_numbers"] = config.common_random_numbers
    extra = config.algorithm_kwargs.get(algorithm, {})
    if algorithm == "GA":
        ga_kwargs = dict(policy_kwargs=policy_kwargs, seed=seed, device="cpu", **genetic)
        return GA("MlpPolicy", config.env_id, **{**ga_kwargs, **extra})
    env = make_env(config, algorithm, seed)
    model_class = MODEL_CLASSES[algorithm]
    if algorithm in EXPLORER_LEARNERS:
        return model_class("MlpPolicy", env, **{**gradient, **extra})
    if algorithm in HYBRIDS:
        hybrid_kwargs = dict(
            generation_freq=config.generation_freq,
            genetic_updates_per_step=config.genetic_updates_per_step,
            population_env=config.env_id,
            **gradient,
            **genetic,
        )
        return model_class("MlpPolicy", env, **{**hybrid_kwargs, **extra})
    if algorithm in PLAIN_LEARNERS:
        assert env.action_space.shape is not None
        n_actions = env.action_space.shape[0]
        noise = NormalActionNoise(np.zeros(n_actions), config.ddpg_noise * np.ones(n_actions))
        return model_class("MlpPolicy", env, **{**dict(action_noise=noise, **gradient), **extra})
    ars_kwargs = dict(
        n_delta=config.ars_n_delta,
        delta_std=config.ars_delta_std,
        learning_rate=config.ars_learning_rate,
        seed=seed,
        device="cpu",
    )
    return ARS("LinearPolicy", env, **{**ars_kwargs, **extra})


def final_members(model: BaseAlgorithm) -> dict[str, Any]:
    """
    :return: What a user of the trained model could deploy, by name: ``agent`` (the learner's actor, or ARS's
        policy), ``champion`` (GA / X-DDPG: the champion the generations chose, before the final challenge),
        ``deployed`` (what the package says to deploy: ``model.champion`` for GA / X-DDPG, the agent for the others)
        and ``population_best`` (GA / X-DDPG: the last generation's fittest individual by scalar fitness, what ERL
        reports beside its agent)
    """
    members: dict[str, Any] = {}
    actor = learner_actor(model)
    if actor is not None:
        members["agent"] = actor
    elif not isinstance(model, EvolutionMixin):  # ARS: its own policy
        members["agent"] = model
    if not isinstance(model, EvolutionMixin):
        members["deployed"] = members["agent"]
        return members
    if model.champion_state.crowned:
        challenge = getattr(model, "final_challenge", None)
        previous = challenge.previous_champion if challenge is not None and challenge.crowned else None
        deployed = model.champion
        members["champion"] = deployed if previous is None else model.individual(previous)
        members["deployed"] = deployed
    result = model.last_generation
    if result is not None and np.isfinite(result.fitness).any():
        members["population_best"] = model.individual(result.population[int(np.nanargmax(result.fitness))])
    return members


def _distribution_json(distribution: FitnessDistribution) -> dict[str, Any]:
    return dict(distribution.summary(), returns=[float(r) for r in distribution.returns])


def _field_defaults() -> dict[str, Any]:
    """:return: The default of every :class:`StudyConfig` setting that has one, as ``config.json`` writes it"""
    defaults = {}
    for item in dataclasses.fields(StudyConfig):
        if item.default is not dataclasses.MISSING:
            defaults[item.name] = item.default
        elif item.default_factory is not dataclasses.MISSING:
            defaults[item.name] = item.default_factory()
    return json.loads(json.dumps(defaults))


def _start_run(config: StudyConfig, algorithm: str, seed: int, checkpoint: RunCheckpoint) -> tuple[BaseAlgorithm, Any]:
    """
    :return: The run's model and, when it continues from ``checkpoint``, the checkpoint's state (else None: a new run
        in a new folder)
    :raises ValueError: if the checkpoint was written with other settings
    """
    run_dir = config.run_dir(algorithm, seed)
    settings = dict(dataclasses.asdict(config), algorithm=algorithm, seed=seed)
    settings.pop("seeds")  # the study's other seeds do not change this run
    config_path = os.path.join(run_dir, "config.json")
    if checkpoint.exists():
        with open(config_path) as file:
            saved = json.load(file)
        saved.pop("seeds", None)
        for name, default in _field_defaults().items():
            saved.setdefault(name, default)  # a setting added since the checkpoint's run: it ran with the default
        if saved != json.loads(json.dumps(settings)):
            raise ValueError(
                f"{run_dir} holds a checkpoint of a run with other settings ({config_path}): delete the folder to "
                "restart it, or run with the settings it was started with"
            )
        # A new env seed, so the resumed run does not replay the episodes its start played.
        env_seed = seed + 1 + checkpoint.load_state().num_timesteps
        model, state = checkpoint.load(MODEL_CLASSES[algorithm], make_env(config, algorithm, env_seed))
        checkpoint.truncate_csvs(state)
        return model, state
    if os.path.isdir(run_dir):
        shutil.rmtree(run_dir)  # an incomplete earlier try without a checkpoint: restart it
    os.makedirs(run_dir)
    with open(config_path, "w") as file:
        json.dump(dict(settings, seeds=config.seeds), file, indent=1)
    th.manual_seed(seed)
    return make_model(config, algorithm, seed), None


def run_one(config: StudyConfig, algorithm: str, seed: int) -> dict[str, Any]:
    """
    Train one algorithm with one seed, writing its files and checkpoints as it goes (continuing from its last
    checkpoint if it has one); then estimate the final champion's / agent's distribution and write ``final.json``.

    :param config: The study settings
    :param algorithm: One of :data:`ALGORITHMS`
    :param seed: Seed of the run
    :return: The content of ``final.json``
    """
    run_dir = config.run_dir(algorithm, seed)
    checkpoint = RunCheckpoint(run_dir)
    model, resumed = _start_run(config, algorithm, seed, checkpoint)
    clock = StudyClock()
    # Measurement seeds differ from the training seeds, so that no measured episode was seen in training.
    measure_seed = 1_000_003 + seed
    measuring: list[Any] = [
        LearningCurveCallback(
            config.env_id,
            config.eval_freq,
            config.n_curve_episodes,
            os.path.join(run_dir, "curve.csv"),
            seed=measure_seed,
            clock=clock,
            verbose=config.verbose,
        )
    ]
    if algorithm in ("GA", *HYBRIDS):
        measuring.insert(
            0,
            FitnessDistributionCallback(
                config.n_distribution_episodes,
                os.path.join(run_dir, "distributions.csv"),
                os.path.join(run_dir, "generations.csv"),
                seed=measure_seed,
                clock=clock,
                verbose=config.verbose,
            ),
        )
    csv_names = ["curve.csv", "distributions.csv", "generations.csv"]

    def checkpoint_state() -> CheckpointState:
        sizes = {n: os.path.getsize(os.path.join(run_dir, n)) for n in csv_names if os.path.exists(os.path.join(run_dir, n))}
        return CheckpointState(
            num_timesteps=model.num_timesteps,
            training_s=clock.training_seconds(),
            training_cpu_s=clock.training_cpu_seconds(),
            csv_sizes=sizes,
            callbacks={type(c).__name__: c.state_dict() for c in measuring},
            rng=global_rng_state(),
        )

    callbacks = list(measuring)  # the checkpoint last: what the measuring callbacks wrote is in its CSV sizes
    if config.checkpoint_freq:
        callbacks.append(CheckpointCallback(checkpoint, config.checkpoint_freq, checkpoint_state))
    start = time.perf_counter()
    if resumed is None:
        clock.start()
        model.learn(config.budget, callback=callbacks)
    else:
        for callback in measuring:
            callback.load_state_dict(resumed.callbacks[type(callback).__name__])
        clock.start(resumed.training_s, resumed.training_cpu_s)
        if config.verbose:
            print(f"[study] resuming {algorithm} seed {seed} from its checkpoint at {model.num_timesteps} steps", flush=True)
        model.learn(config.budget - model.num_timesteps, callback=callbacks, reset_num_timesteps=False)
    train_wall_s = clock.training_seconds()
    train_cpu_s = clock.training_cpu_seconds()

    final: dict[str, Any] = dict(
        env=config.env_label,
        env_id=config.env_id,
        algorithm=algorithm,
        seed=seed,
        budget=config.budget,
        env_steps=int(model.num_timesteps),
        eval_steps=int(getattr(model, "eval_timesteps", 0)),
        explorer_steps=int(getattr(model, "explorer_timesteps", model.num_timesteps if algorithm != "GA" else 0)),
        generations=int(getattr(model, "generation", 0)),
        gradient_steps=int(getattr(model, "_n_updates", 0)),
        genetic_gradient_steps=int(getattr(model, "genetic_updates", 0)),
        train_wall_s=train_wall_s,
        train_cpu_s=train_cpu_s,
        resumed=resumed is not None,
        distributions={},
    )
    measured: dict[int, dict[str, Any]] = {}  # one member under two names is measured once
    for name, member in final_members(model).items():
        if id(member) not in measured:
            distribution = estimate_fitness_distribution(
                member, config.env_id, config.n_distribution_episodes, seed=measure_seed
            )
            measured[id(member)] = _distribution_json(distribution)
        final["distributions"][name] = measured[id(member)]
    challenge = getattr(model, "final_challenge", None)
    if challenge is not None:
        final["final_crowned"] = bool(challenge.crowned)
        final["final_trial_episodes"] = int(challenge.trial_episodes)
    final["held_out_steps"] = int(getattr(model, "held_out_timesteps", 0))
    if isinstance(model, EvolutionMixin) and "champion" in final["distributions"]:
        final["champion_scalar_fitness"] = float(model.champion_fitness)
        final["champion_fitness_episodes"] = len(model.champion_returns)
    final["total_wall_s"] = time.perf_counter() - start
    if isinstance(model, EvolutionMixin):
        model.close_population_evaluator()
    if model.env is not None:
        model.env.close()
    # Written last: its presence marks the run complete.
    with open(os.path.join(run_dir, "final.json"), "w") as file:
        json.dump(final, file, indent=1)
    checkpoint.remove()
    return final


def run_study(config: StudyConfig) -> list[dict[str, Any]]:
    """
    Every (seed, algorithm) run of the study not completed yet, seed by seed (so a study cut short has whole
    seeds of every algorithm), then the figures and the table.

    :param config: The study settings
    :return: The ``final.json`` content of every run done now
    """
    th.set_num_threads(1)
    done = []
    runs = [(seed, algorithm) for seed in config.seeds for algorithm in config.algorithms]
    for i, (seed, algorithm) in enumerate(runs):
        if os.path.exists(os.path.join(config.run_dir(algorithm, seed), "final.json")):
            if config.verbose:
                print(f"[study] {i + 1}/{len(runs)} {config.env_label} {algorithm} seed {seed}: done before, skipped")
            continue
        if config.verbose:
            print(
                f"[study] {i + 1}/{len(runs)} {config.env_label} {algorithm} seed {seed}: {config.budget} env steps",
                flush=True,
            )
        final = run_one(config, algorithm, seed)
        done.append(final)
        if config.verbose:
            means = ", ".join(f"{k} {v['mean']:.1f}" for k, v in final["distributions"].items())
            print(
                f"[study] {algorithm} seed {seed} done: {final['env_steps']} env steps, "
                f"{final['train_wall_s']:.0f} s training ({final['total_wall_s']:.0f} s with measurement); "
                f"final {config.n_distribution_episodes}-episode means: {means}",
                flush=True,
            )
    return done
