"""The Generalization Limit study's runner: each algorithm trained on one env with the same budget of env steps."""

import dataclasses
import json
import os
import shutil
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from sb3_xddpg.common.evolution import EvolutionaryAlgorithm
from sb3_xddpg.common.results import ORIGINS
from sb3_xddpg.study.callbacks import FitnessDistributionCallback, LearningCurveCallback
from sb3_xddpg.study.checkpoint import CheckpointCallback, CheckpointState, RunCheckpoint, global_rng_state
from sb3_xddpg.study.config import (
    ALGORITHMS,
    EXPLORER_LEARNERS,
    HYBRIDS,
    MODEL_CLASSES,
    PAPER_ALGORITHMS,
    PLAIN_LEARNERS,
    StudyConfig,
    make_env,
    make_model,
)
from sb3_xddpg.study.distribution import FitnessDistribution, estimate_fitness_distribution, learner_actor
from sb3_xddpg.study.episodes import record_episodes
from sb3_xddpg.study.records import StudyClock
from sb3_xddpg.study.rerun import RUN_KEYS, stamp

__all__ = [
    "ALGORITHMS",
    "EXPLORER_LEARNERS",
    "HYBRIDS",
    "MODEL_CLASSES",
    "PAPER_ALGORITHMS",
    "PLAIN_LEARNERS",
    "StudyConfig",
    "final_members",
    "make_env",
    "make_model",
    "run_one",
    "run_study",
]


def final_members(model: BaseAlgorithm) -> dict[str, Any]:
    """
    :param model: A trained model of the study
    :return: What a user could deploy, by name: ``agent`` (the learner's actor, or ARS's policy), ``champion`` (the
        generations' champion, before the final challenge), ``deployed`` (``model.champion``, else the agent) and
        ``population_best`` (the last generation's fittest by scalar fitness, as ERL reports)
    """
    members: dict[str, Any] = {}
    actor = learner_actor(model)
    if actor is not None:
        members["agent"] = actor
    elif not isinstance(model, EvolutionaryAlgorithm):  # ARS: its own policy
        members["agent"] = model
    if not isinstance(model, EvolutionaryAlgorithm):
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
    """:return: ``distribution`` as ``final.json`` writes it: its summary and its returns"""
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


def _run_settings(config: StudyConfig, algorithm: str, seed: int) -> dict[str, Any]:
    """:return: The settings of the run, as ``config.json`` holds them but the study's seeds (which do not change it)"""
    settings = dict(dataclasses.asdict(config), algorithm=algorithm, seed=seed)
    settings.pop("seeds")  # the study's other seeds do not change this run
    return settings


def _resume_run(
    config: StudyConfig, algorithm: str, seed: int, checkpoint: RunCheckpoint
) -> tuple[BaseAlgorithm, CheckpointState]:
    """:return: The run's model and the checkpoint's state, the results CSVs cut back to their size at the checkpoint"""
    run_dir = config.run_dir(algorithm, seed)
    config_path = os.path.join(run_dir, "config.json")
    with open(config_path) as file:
        saved = json.load(file)
    for key in RUN_KEYS:
        if key not in ("algorithm", "seed"):
            saved.pop(key, None)  # the study's seeds and the stage stamp do not change this run
    for name, default in _field_defaults().items():
        saved.setdefault(name, default)  # a setting added since the checkpoint's run: it ran with the default
    if saved != json.loads(json.dumps(_run_settings(config, algorithm, seed))):
        raise ValueError(
            f"{run_dir} holds a checkpoint of a run with other settings ({config_path}): delete the folder to "
            "restart it, or run with the settings it was started with"
        )
    # A new env seed, so that new episodes (a checkpoint without the open ones) are not those the run's start played.
    env_seed = seed + 1 + checkpoint.load_state().num_timesteps
    model, state = checkpoint.load(MODEL_CLASSES[algorithm], make_env(config, algorithm, env_seed))
    checkpoint.truncate_csvs(state)
    return model, state


def _start_run(config: StudyConfig, algorithm: str, seed: int, checkpoint: RunCheckpoint) -> tuple[BaseAlgorithm, Any]:
    """:return: The run's model and, continuing from ``checkpoint`` (which must have its settings), its state, else None"""
    if checkpoint.exists():
        return _resume_run(config, algorithm, seed, checkpoint)
    run_dir = config.run_dir(algorithm, seed)
    if os.path.isdir(run_dir):
        shutil.rmtree(run_dir)  # an incomplete earlier try without a checkpoint: restart it
    os.makedirs(run_dir)
    with open(os.path.join(run_dir, "config.json"), "w") as file:
        json.dump(dict(_run_settings(config, algorithm, seed), seeds=config.seeds, **stamp()), file, indent=1)
    th.manual_seed(seed)
    return make_model(config, algorithm, seed), None


def _measuring_callbacks(config: StudyConfig, algorithm: str, run_dir: str, measure_seed: int, clock: StudyClock) -> list[Any]:
    """:return: The run's measuring callbacks: the fitness distributions first (GA / X-DDPG), then the learning curve"""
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
    return measuring


def _checkpoint_state_of(
    model: BaseAlgorithm, run_dir: str, clock: StudyClock, measuring: list[Any]
) -> Callable[[], CheckpointState]:
    """:return: What returns the run's :class:`CheckpointState` at the moment it is called"""
    csv_names = ["curve.csv", "distributions.csv", "generations.csv"]

    def checkpoint_state() -> CheckpointState:
        env = model.get_env()
        sizes = {n: os.path.getsize(os.path.join(run_dir, n)) for n in csv_names if os.path.exists(os.path.join(run_dir, n))}
        return CheckpointState(
            num_timesteps=model.num_timesteps,
            training_s=clock.training_seconds(),
            training_cpu_s=clock.training_cpu_seconds(),
            csv_sizes=sizes,
            callbacks={type(c).__name__: c.state_dict() for c in measuring},
            rng=global_rng_state(),
            episodes=record_episodes(env) if isinstance(model, OffPolicyAlgorithm) and env is not None else None,
        )

    return checkpoint_state


def _train(
    config: StudyConfig,
    algorithm: str,
    seed: int,
    model: BaseAlgorithm,
    resumed: CheckpointState | None,
    measuring: list[Any],
    callbacks: list[Any],
    clock: StudyClock,
) -> None:
    """Train the run's model up to the budget, from the start or from ``resumed``, its clock started right before."""
    if resumed is None:
        clock.start()
        model.learn(config.budget, callback=callbacks)
        return
    for callback in measuring:
        callback.load_state_dict(resumed.callbacks[type(callback).__name__])
    clock.start(resumed.training_s, resumed.training_cpu_s)
    if config.verbose:
        print(f"[study] resuming {algorithm} seed {seed} from its checkpoint at {model.num_timesteps} steps", flush=True)
    model.learn(config.budget - model.num_timesteps, callback=callbacks, reset_num_timesteps=False)


def _final_counts(
    config: StudyConfig, algorithm: str, seed: int, model: BaseAlgorithm, clock: StudyClock, resumed: bool
) -> dict[str, Any]:
    """:return: The beginning of ``final.json``: the run, its step counts and training time, no distribution yet"""
    train_wall_s = clock.training_seconds()
    train_cpu_s = clock.training_cpu_seconds()
    return dict(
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
        resumed=resumed,
        distributions={},
    )


def _measure_final(final: dict[str, Any], config: StudyConfig, model: BaseAlgorithm, measure_seed: int) -> None:
    """Add to ``final`` the distribution of each of :func:`final_members`, the final challenge's and the champion's facts."""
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
    if isinstance(model, EvolutionaryAlgorithm) and "champion" in final["distributions"]:
        final["champion_scalar_fitness"] = float(model.champion_fitness)
        final["champion_fitness_episodes"] = len(model.champion_returns)
    if isinstance(model, EvolutionaryAlgorithm):
        # Where the champion and the last population came from (initial, offspring, guided, injected).
        final["champion_origin"] = ORIGINS[model.search.champion_origin]
        final["population_origins"] = {name: int((model.search.origins == code).sum()) for code, name in enumerate(ORIGINS)}


def _close(model: BaseAlgorithm) -> None:
    """:param model: The run's trained model, whose env is closed (``learn`` released its population's workers)"""
    if model.env is not None:
        model.env.close()


def run_one(config: StudyConfig, algorithm: str, seed: int) -> dict[str, Any]:
    """
    Train one algorithm with one seed (from its last checkpoint, if any), then measure it and write ``final.json``.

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
    measuring = _measuring_callbacks(config, algorithm, run_dir, measure_seed, clock)
    callbacks = list(measuring)  # the checkpoint last: what the measuring callbacks wrote is in its CSV sizes
    if config.checkpoint_freq:
        make_state = _checkpoint_state_of(model, run_dir, clock, measuring)
        callbacks.append(CheckpointCallback(checkpoint, config.checkpoint_freq, make_state))
    start = time.perf_counter()
    _train(config, algorithm, seed, model, resumed, measuring, callbacks, clock)
    final = _final_counts(config, algorithm, seed, model, clock, resumed is not None)
    _measure_final(final, config, model, measure_seed)
    final["total_wall_s"] = time.perf_counter() - start
    _close(model)
    # Written last: its presence marks the run complete.
    with open(os.path.join(run_dir, "final.json"), "w") as file:
        json.dump(final, file, indent=1)
    checkpoint.remove()
    return final


def run_study(config: StudyConfig) -> list[dict[str, Any]]:
    """
    Every run of the study not completed yet, seed by seed (so a study cut short has whole seeds of every algorithm).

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
