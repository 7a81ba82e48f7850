import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import DDPG
from torch import nn

from sb3_xddpg.common import population as population_module
from sb3_xddpg.common.evaluation import InProcessEvaluator, ObservationNormalizer, rollout_population
from sb3_xddpg.common.evaluation.in_process import transition_layout
from sb3_xddpg.common.population import StackedActor, actor_to_vector, initial_population, vector_to_actor


def make_actor(env_id="Pendulum-v1", net_arch=(16, 16), **policy_kwargs):
    model = DDPG("MlpPolicy", env_id, policy_kwargs=dict(net_arch=list(net_arch), **policy_kwargs), seed=0)
    return model.policy.make_actor().to("cpu")


def predict_loop_returns(env_id, actor, population, seeds):
    """Reference: one individual and one episode at a time with SB3's predict()."""
    env = gym.make(env_id)
    returns = np.zeros(seeds.shape)
    for i, params in enumerate(population):
        vector_to_actor(params, actor)
        for j, seed in enumerate(seeds[i]):
            obs, _ = env.reset(seed=int(seed))
            done = False
            while not done:
                action, _ = actor.predict(obs, deterministic=True)
                obs, reward, terminated, truncated, _ = env.step(action)
                returns[i, j] += reward
                done = terminated or truncated
    return returns


@pytest.mark.parametrize("net_arch", [(16, 16), (400, 300)])
def test_batched_forward_equals_each_actor(net_arch):
    actor = make_actor(net_arch=net_arch)
    stacked = StackedActor(actor)
    assert stacked.stackable
    population = initial_population(actor, 5)
    obs = np.random.default_rng(0).normal(size=(5, 7, 3)).astype(np.float32)
    batched = stacked.forward(stacked.stack(population), obs)
    for i in range(5):
        vector_to_actor(population[i], actor)
        with th.no_grad():
            expected = actor(th.as_tensor(obs[i])).numpy()
        np.testing.assert_allclose(batched[i], expected, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("stackable", [True, False])
def test_selecting_from_a_stack_equals_stacking_the_rows(stackable):
    actor = make_actor(net_arch=(16, 16))
    if not stackable:
        actor.mu = nn.Sequential(nn.Linear(3, 8), nn.LayerNorm(8), nn.ReLU(), nn.Linear(8, 1), nn.Tanh())
    stacked_actor = StackedActor(actor)
    assert stacked_actor.stackable == stackable
    population = initial_population(actor, 5)
    rows = np.array([4, 1, 3])
    obs = np.random.default_rng(1).normal(size=(3, 2, 3)).astype(np.float32)
    selected = stacked_actor.select(stacked_actor.stack(population), rows)
    expected = stacked_actor.forward(stacked_actor.stack(population[th.as_tensor(rows)]), obs)
    np.testing.assert_array_equal(stacked_actor.forward(selected, obs), expected)


def test_batched_rollouts_equal_the_predict_loop():
    actor = make_actor()
    population = initial_population(actor, 3)
    seeds = np.arange(6).reshape(3, 2) + 100
    evaluator = InProcessEvaluator(lambda: gym.make("Pendulum-v1"), actor)
    rollout = evaluator.evaluate(population, seeds)
    expected = predict_loop_returns("Pendulum-v1", make_actor(), population, seeds)
    np.testing.assert_allclose(rollout.returns, expected, rtol=1e-4)
    assert rollout.lengths.tolist() == [[200, 200]] * 3
    assert rollout.n_steps == len(rollout.transitions) == 1200
    assert np.bincount(rollout.transitions.individuals).tolist() == [400, 400, 400]
    # Same seeds, same results; waves of fewer environments give the same results too.
    again = InProcessEvaluator(lambda: gym.make("Pendulum-v1"), actor, max_envs=3).evaluate(population, seeds)
    np.testing.assert_allclose(again.returns, rollout.returns, rtol=1e-6)


def test_fallback_path_for_unstackable_architectures(caplog, monkeypatch):
    monkeypatch.setattr(population_module, "_ANNOUNCED", set())  # no architecture announced yet in this process
    actor = make_actor(net_arch=(8,))
    actor.mu = nn.Sequential(nn.Linear(3, 8), nn.LayerNorm(8), nn.ReLU(), nn.Linear(8, 1), nn.Tanh())
    with caplog.at_level("WARNING"):
        stacked = StackedActor(actor)
        StackedActor(actor)
    assert not stacked.stackable and caplog.text.count("cannot be stacked") == 1  # said once
    assert "LayerNorm" in caplog.text  # naming what cannot be stacked
    population = initial_population(actor, 2)
    seeds = np.array([[3], [4]])
    rollout = rollout_population([gym.make("Pendulum-v1") for _ in range(2)], stacked, population, seeds)
    np.testing.assert_allclose(rollout.returns, predict_loop_returns("Pendulum-v1", actor, population, seeds), rtol=1e-4)


def test_transitions_are_consistent_with_the_episodes():
    actor = make_actor("LunarLanderContinuous-v3", net_arch=(16,))
    population = initial_population(actor, 2)
    rollout = InProcessEvaluator(lambda: gym.make("LunarLanderContinuous-v3"), actor).evaluate(
        population, np.array([[1, 2], [3, 4]])
    )
    t = rollout.transitions
    assert t.observations.dtype == np.float32 and t.actions.dtype == np.float32
    assert np.all(np.abs(t.actions) <= 1.0)
    # One done per episode, and the per-individual reward sums are the returns.
    assert t.dones.sum() == 4
    for i in range(2):
        assert np.isclose(t.rewards[t.individuals == i].sum(), rollout.returns[i].sum(), rtol=1e-4)


def test_transitions_chain_into_whole_episodes():
    """Each episode's rows, in step order, start at its reset observation and chain next_obs -> obs."""
    env_id = "LunarLanderContinuous-v3"  # episodes of different lengths: the lockstep batch thins as they end
    actor = make_actor(env_id, net_arch=(16,))
    population = initial_population(actor, 3)
    seeds = np.arange(6).reshape(3, 2) + 7
    rollout = InProcessEvaluator(lambda: gym.make(env_id), actor).evaluate(population, seeds)
    t = rollout.transitions
    episode, step = transition_layout(rollout.lengths, max_envs=128)
    assert len(set(rollout.lengths.reshape(-1).tolist())) > 1
    for i in range(3):
        for j in range(2):
            rows = np.flatnonzero((t.individuals == i) & (episode == j))
            rows = rows[np.argsort(step[rows])]
            assert step[rows].tolist() == list(range(rollout.lengths[i, j]))
            reset_obs, _ = gym.make(env_id).reset(seed=int(seeds[i, j]))
            np.testing.assert_array_equal(t.observations[rows[0]], reset_obs.astype(np.float32))
            np.testing.assert_array_equal(t.observations[rows[1:]], t.next_observations[rows[:-1]])
            assert t.dones[rows].tolist() == [0.0] * (len(rows) - 1) + [1.0]
            assert np.isclose(t.rewards[rows].astype(np.float64).sum(), rollout.returns[i, j])


def test_observation_normalizer_matches_vec_normalize():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    venv = VecNormalize(make_vec_env("Pendulum-v1", n_envs=2, seed=0))
    venv.reset()
    for _ in range(50):
        venv.step(np.array([venv.action_space.sample() for _ in range(2)]))
    normalizer = ObservationNormalizer.from_vec_normalize(venv)
    obs = np.random.default_rng(0).normal(size=(4, 3)).astype(np.float32) * 5
    np.testing.assert_allclose(normalizer(obs), venv.normalize_obs(obs), rtol=1e-5)
    assert ObservationNormalizer.from_vec_normalize(VecNormalize(make_vec_env("Pendulum-v1"), norm_obs=False)) is None


def test_actor_vector_roundtrip():
    actor = make_actor()
    vector = actor_to_vector(actor)
    other = make_actor()
    vector_to_actor(vector, other)
    assert th.equal(actor_to_vector(other), vector)
