"""
The worker-process and Ray evaluators give the in-process results (returns, lengths, transitions in the same
order), keep NaN fitness as NaN, and name the worker and the individual when a worker raises or dies.

Worker pools are started once per module (starting processes that import torch costs seconds on 2 cores).
"""

import os
import sys
import time
from functools import partial

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import RETURN_TOLERANCE, assert_warned_at_caller, tiny_kwargs
from stable_baselines3 import DDPG

from sb3_xddpg import GA, XDDPG, XTD3
from sb3_xddpg.common.evaluation import (
    EvaluationWorkerError,
    InProcessEvaluator,
    ProcessEvaluator,
    check_evaluator_args,
    make_evaluator,
    resolve_evaluator,
)
from sb3_xddpg.common.evaluation.workers import split_population, usable_cores
from sb3_xddpg.common.population import initial_population
from sb3_xddpg.common.results import GUIDED, INJECTED

ENV_ID = "LunarLanderContinuous-v3"  # deterministic for a reset seed, and episodes of different lengths
NAN_SEED, RAISE_SEED, EXIT_SEED = 1_000, 2_000, 3_000


def faulty_env_fn():
    """LunarLander, except for three reset seeds: NaN rewards, an exception, or the process exiting."""

    # Defined inside the function so that cloudpickle sends it by value to the workers.
    class Faulty(gym.Wrapper):
        def reset(self, *, seed=None, options=None):
            self.fault_seed = seed
            return self.env.reset(seed=seed, options=options)

        def step(self, action):
            obs, reward, terminated, truncated, info = self.env.step(action)
            if self.fault_seed == NAN_SEED:
                reward = float("nan")
            elif self.fault_seed == RAISE_SEED:
                raise ValueError("boom from the environment")
            elif self.fault_seed == EXIT_SEED:
                os._exit(7)
            return obs, reward, terminated, truncated, info

    return Faulty(gym.make(ENV_ID))


def make_actor(net_arch=(16,)):
    return DDPG("MlpPolicy", ENV_ID, policy_kwargs=dict(net_arch=list(net_arch)), seed=0).policy.make_actor().to("cpu")


def assert_same_rollout(rollout, expected):
    np.testing.assert_array_equal(rollout.lengths, expected.lengths)
    np.testing.assert_allclose(rollout.returns, expected.returns, **RETURN_TOLERANCE)
    for name in expected.transitions.__dataclass_fields__:
        np.testing.assert_allclose(getattr(rollout.transitions, name), getattr(expected.transitions, name), **RETURN_TOLERANCE)
    # With a fitness horizon: the same episodes cut, ended on the same observations.
    assert (rollout.horizon_cut is None) == (expected.horizon_cut is None)
    if expected.horizon_cut is not None:
        np.testing.assert_array_equal(rollout.horizon_cut, expected.horizon_cut)
        np.testing.assert_allclose(rollout.final_observations, expected.final_observations, **RETURN_TOLERANCE)


# Cuts some of the episodes of the seeds below (LunarLander: 67 to 340 steps), not those that end before.
HORIZON = 95


@pytest.fixture(scope="module")
def actor():
    return make_actor()


@pytest.fixture(scope="module")
def population(actor):
    import torch as th

    th.manual_seed(0)
    return initial_population(actor, 3)


@pytest.fixture(scope="module")
def processes(actor):
    # max_envs=3 makes every evaluator play in waves, so the transition order across waves is checked too.
    evaluator = ProcessEvaluator(faulty_env_fn, actor, n_workers=2, max_envs=3)
    yield evaluator
    evaluator.close()
    assert evaluator.processes == []


@pytest.mark.parametrize("shape", [(10, 5, 2), (10, 5, 3), (3, 5, 8), (2, 1, 4), (1, 7, 3), (4, 4, 1)])
def test_split_population_covers_every_episode_once(shape):
    population_size, n_episodes, n_workers = shape
    blocks = split_population(population_size, n_episodes, n_workers)
    assert 1 <= len(blocks) <= n_workers
    count = np.zeros((population_size, n_episodes), dtype=int)
    for rows, cols in blocks:
        count[rows, cols] += 1
    assert (count == 1).all()
    sizes = [(r.stop - r.start) * (c.stop - c.start) for r, c in blocks]
    assert max(sizes) - min(sizes) <= max(n_episodes, population_size)


@pytest.mark.slow
def test_processes_equal_in_process(processes, actor, population):
    seeds = np.arange(9).reshape(3, 3) + 10
    expected = InProcessEvaluator(faulty_env_fn, actor, max_envs=3).evaluate(population, seeds)
    assert len(set(expected.lengths.reshape(-1))) > 1  # episodes of different lengths: the order is not trivial
    rollout = processes.evaluate(population, seeds)
    assert_same_rollout(rollout, expected)
    # Without transitions, and with a wave layout the workers see differently: same returns.
    single_wave = InProcessEvaluator(faulty_env_fn, actor).evaluate(population, seeds, collect_transitions=False)
    again = processes.evaluate(population, seeds, collect_transitions=False)
    assert again.transitions is None
    np.testing.assert_allclose(again.returns, single_wave.returns, **RETURN_TOLERANCE)
    # submit() returns at once; result() gives the same evaluation; one evaluation at a time.
    pending = processes.submit(population, seeds)
    with pytest.raises(RuntimeError, match="already running"):
        processes.submit(population, seeds)
    assert_same_rollout(pending.result(), expected)
    assert pending.ready()
    with pytest.raises(RuntimeError, match="already taken"):
        pending.result()
    # The next submission is allowed once the result was taken; closing the evaluator drops a running one.
    dropped = processes.submit(population, seeds)
    processes.close()
    with pytest.raises(RuntimeError, match="dropped"):
        dropped.result()
    assert_same_rollout(processes.evaluate(population, seeds), expected)  # a new pool
    # With a fitness horizon, in waves: some episodes cut, some ended before it.
    cut = InProcessEvaluator(faulty_env_fn, actor, max_envs=3).evaluate(population, seeds, horizon=HORIZON)
    assert cut.horizon_cut.any() and not cut.horizon_cut.all() and cut.lengths.max() == HORIZON
    assert_same_rollout(processes.evaluate(population, seeds, horizon=HORIZON), cut)


def test_nan_fitness_is_kept(processes, population):
    seeds = np.array([[1, 2], [NAN_SEED, 3], [4, 5]])
    fitness = processes.evaluate(population, seeds, collect_transitions=False).fitness
    assert np.isnan(fitness[1]) and np.isfinite(fitness[[0, 2]]).all()


def test_worker_that_raises_is_named(processes, population):
    seeds = np.array([[1, 2], [3, 4], [RAISE_SEED, 5]])
    with pytest.raises(EvaluationWorkerError, match=r"worker 1 \(pid \d+\) raised while evaluating individual 2 ") as info:
        processes.evaluate(population, seeds)
    assert "seed 2000" in str(info.value) and "ValueError: boom from the environment" in str(info.value)
    assert info.value.workers == [1] and info.value.individuals == [2]
    # The pool is intact and still gives the in-process results.
    seeds[2, 0] = 6
    expected = InProcessEvaluator(faulty_env_fn, processes.actor, max_envs=3).evaluate(population, seeds)
    assert_same_rollout(processes.evaluate(population, seeds), expected)


def test_worker_that_dies_is_named_and_replaced(processes, population):
    seeds = np.array([[EXIT_SEED, 1], [2, 3], [4, 5]])
    with pytest.raises(
        EvaluationWorkerError, match=r"worker 0 \(pid \d+\) died while evaluating individuals 0-1 .*exit code 7"
    ):
        processes.evaluate(population, seeds)
    assert processes.processes == []  # the broken pool was closed
    seeds[0, 0] = 6
    rollout = processes.evaluate(population, seeds, collect_transitions=False)
    assert np.isfinite(rollout.fitness).all() and len(processes.processes) == 2


def test_evaluator_kinds():
    check_evaluator_args("processes", 2)
    with pytest.raises(ValueError, match="evaluator must be one of"):
        check_evaluator_args("threads", None)
    with pytest.raises(ValueError, match="n_eval_workers"):
        check_evaluator_args("processes", 0)
    assert resolve_evaluator("auto", 1) == ("in_process", 1)
    assert resolve_evaluator("auto", 3) == ("processes", 3)
    assert resolve_evaluator("ray", None) == ("ray", None)
    # Asynchronous generations: workers, leaving a core to the learner unless told how many.
    assert resolve_evaluator("auto", None, async_generations=True) == ("processes", max(1, usable_cores() - 1))
    assert resolve_evaluator("auto", 3, async_generations=True) == ("processes", 3)
    assert isinstance(make_evaluator("in_process", faulty_env_fn, make_actor()), InProcessEvaluator)
    evaluator = make_evaluator("processes", faulty_env_fn, make_actor(), 2)
    assert isinstance(evaluator, ProcessEvaluator) and evaluator.n_workers == 2 and evaluator.processes == []  # lazy


@pytest.mark.slow
def test_ga_with_worker_processes_equals_in_process():
    from sb3_xddpg import GA

    kwargs = dict(population_size=4, n_eval_episodes=2, policy_kwargs=dict(net_arch=[16]), seed=3)
    reference = GA("MlpPolicy", "Pendulum-v1", evaluator="in_process", **kwargs).learn(4_000)
    model = GA("MlpPolicy", "Pendulum-v1", evaluator="processes", n_eval_workers=2, **kwargs)
    try:
        model.learn(4_000)
        assert isinstance(model.population_evaluator, ProcessEvaluator)
        assert model.generation == reference.generation >= 2
        np.testing.assert_allclose(model.last_generation.fitness, reference.last_generation.fitness, **RETURN_TOLERANCE)
        assert th.equal(model.population, reference.population)
    finally:
        model.close_population_evaluator()


@pytest.mark.slow
def test_ray_evaluator_equals_in_process(actor, population):
    ray = pytest.importorskip("ray", reason="Ray is not installed (pip install sb3-xddpg[ray])")
    from sb3_xddpg.common.evaluation import RayEvaluator

    # Ray's workers cannot import this test module: send its functions by value.
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    evaluator = RayEvaluator(faulty_env_fn, actor, max_envs=3)
    try:
        assert evaluator.n_workers == 2
        seeds = np.arange(6).reshape(3, 2) + 20
        expected = InProcessEvaluator(faulty_env_fn, actor, max_envs=3).evaluate(population, seeds)
        assert_same_rollout(evaluator.evaluate(population, seeds), expected)
        cut = InProcessEvaluator(faulty_env_fn, actor, max_envs=3).evaluate(population, seeds, horizon=HORIZON)
        assert cut.horizon_cut.any()
        assert_same_rollout(evaluator.evaluate(population, seeds, horizon=HORIZON), cut)
        seeds[1, 1] = RAISE_SEED
        with pytest.raises(
            EvaluationWorkerError, match=r"Ray worker 0 \(pid \d+ on .*\) raised while evaluating individual 1 "
        ):
            evaluator.evaluate(population, seeds)
    finally:
        evaluator.close()
        ray.shutdown()


def learn_recording_generations(model, total_timesteps):
    """:return: Every generation ``model`` runs or folds in during ``learn(total_timesteps)``."""
    results, store = [], model._learn_from_generation
    model._learn_from_generation = lambda result: (results.append(result), store(result))
    try:
        model.learn(total_timesteps)
    finally:
        model.close_population_evaluator()
    return results


@pytest.mark.slow
def test_async_generations_overlap_gradient_steps_and_keep_the_ga_sequence():
    from conftest import tiny_kwargs

    from sb3_xddpg import XDDPG

    with pytest.raises(ValueError, match="async_generations=True needs an evaluator with workers"):
        XDDPG("MlpPolicy", "Pendulum-v1", **tiny_kwargs(XDDPG, async_generations=True, evaluator="in_process"))
    model = XDDPG("MlpPolicy", "Pendulum-v1", **tiny_kwargs(XDDPG, async_generations=True, n_eval_workers=1))
    assert isinstance(model.population_evaluator, ProcessEvaluator)  # "auto" means workers here
    assert model.population_evaluator.n_workers == 1
    generations = learn_recording_generations(model, 4_000)
    reference = learn_recording_generations(XDDPG("MlpPolicy", "Pendulum-v1", **tiny_kwargs(XDDPG)), 4_000)

    assert len(generations) == len(reference) == model.generation == 2
    assert model._pending_generation is None  # learn() folded the last generation in
    # Folded in at the earliest after the next explorer step, hence after at least one more gradient step.
    assert all(g.gradient_steps_during_evaluation >= 1 for g in generations)
    assert all(g.gradient_steps_during_evaluation == 0 for g in reference)
    assert model.num_timesteps == model.explorer_timesteps + model.eval_timesteps
    assert sum(g.rollout.n_steps for g in generations) == 2 * 4 * 200  # 2 generations x 4 individuals x 1 episode
    challenge = sum(r.n_steps for r in model.final_challenge.held_out)  # the deployed-policy rule's episodes
    assert model.eval_timesteps == sum(g.n_steps for g in generations) + challenge  # held-out episodes included
    assert all(g.held_out for g in generations)
    assert model.replay_buffer.memory_sizes()["genetic"] == model.eval_timesteps
    # Until the first submission both runs are the same; the GA draws its randomness in the same order, so the
    # second generation differs only by the rows the learner made: the injected actor and the guided offspring
    # (trained on critics that saw different transitions meanwhile).
    np.testing.assert_allclose(generations[0].fitness, reference[0].fitness, **RETURN_TOLERANCE)
    assert (generations[0].population == reference[0].population).all()
    assert (generations[1].origins == reference[1].origins).all()
    drawn = th.as_tensor(~np.isin(generations[1].origins, (GUIDED, INJECTED)))
    assert 0 < drawn.sum() < len(drawn)
    assert (generations[1].population[drawn] == reference[1].population[drawn]).all()
    assert not (generations[1].population[-1] == reference[1].population[-1]).all()


@pytest.mark.slow
@pytest.mark.parametrize("model_class", [GA, XDDPG, XTD3])
def test_learn_stops_its_worker_processes_when_it_returns(monkeypatch, model_class):
    # An idle model holds no workers; the next learn starts them again.
    started = []
    start = ProcessEvaluator._start

    def recording_start(evaluator):
        start(evaluator)
        started.extend(evaluator.processes)

    monkeypatch.setattr(ProcessEvaluator, "_start", recording_start)
    model = model_class("MlpPolicy", "Pendulum-v1", **tiny_kwargs(model_class, evaluator="processes", n_eval_workers=1))
    try:
        model.learn(3_000)
        assert model.generation >= 1 and len(started) == 1
        assert not started[0].is_alive()
        model.learn(3_000, reset_num_timesteps=False)
        assert len(started) == 2 and not started[1].is_alive()
    finally:
        model.close_population_evaluator()


@pytest.mark.slow
def test_a_second_ray_model_gets_the_cpus_the_first_used(monkeypatch):
    # Each Ray worker takes a CPU of the cluster while it lives: a first model that kept its workers after learn()
    # left none to a second model's, which then waited for them for ever.
    ray = pytest.importorskip("ray", reason="Ray is not installed (pip install sb3-xddpg[ray])")
    from sb3_xddpg.common.evaluation import RayEvaluator

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        first = GA("MlpPolicy", "Pendulum-v1", **tiny_kwargs(GA, evaluator="ray")).learn(1_500)
        assert first.generation >= 1
        deadline = time.monotonic() + 30  # Ray frees a killed actor's CPU asynchronously
        while ray.available_resources().get("CPU", 0.0) < 2 and time.monotonic() < deadline:
            time.sleep(0.2)
        assert ray.available_resources().get("CPU", 0.0) == 2, "the first model's workers still hold CPUs"
        second = GA("MlpPolicy", "Pendulum-v1", **tiny_kwargs(GA, evaluator="ray", seed=1)).learn(1_500)
        assert second.generation >= 1
        # Workers that cannot have a CPU yet are said to wait, not left to hang in silence.
        monkeypatch.setattr(ray, "available_resources", lambda: {"CPU": 0.0})
        evaluator = RayEvaluator(partial(gym.make, "Pendulum-v1"), first.new_actor(), n_workers=1)
        try:
            with pytest.warns(UserWarning, match=r"Ray has 0 free CPUs of 2 for 1 new workers .*n_eval_workers") as record:
                evaluator.evaluate(first.population[:1], np.array([[7]]))
            assert_warned_at_caller(record, "free CPUs")
        finally:
            evaluator.close()
    finally:
        ray.shutdown()
