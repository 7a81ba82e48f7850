import numpy as np
import pytest
from conftest import tiny_kwargs
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.noise import NormalActionNoise

from sb3_xddpg import AEDDPG
from sb3_xddpg.common.noise import ExplorerActionNoise, RandomWalkActionNoise, ScaledActionNoise, default_explorer_noise_scales


def test_random_walk_noise_accumulates_and_resets():
    np.random.seed(0)
    noise = RandomWalkActionNoise(np.zeros(2), 0.1 * np.ones(2), bound=np.inf)
    walk = np.array([noise() for _ in range(2_000)])
    increments = np.diff(walk, axis=0)
    assert abs(increments.std() - 0.1) < 0.01
    assert np.abs(walk[-1]).max() > 0.5  # a walk wanders away; white noise of std 0.1 would not
    noise.reset()
    assert np.abs(noise()).max() < 0.5  # back at the mean, one step away
    bounded = RandomWalkActionNoise(np.zeros(1), np.ones(1), bound=0.3)
    assert np.abs([bounded() for _ in range(500)]).max() <= 0.3


def test_explorer_noise_scales_each_explorer():
    np.random.seed(0)
    noise = ExplorerActionNoise(NormalActionNoise(np.zeros(1), np.ones(1)), [0.0, 1.0, 3.0])
    samples = np.array([noise() for _ in range(4_000)])[:, :, 0]
    assert np.all(samples[:, 0] == 0.0)
    np.testing.assert_allclose(samples[:, 1:].std(axis=0), [1.0, 3.0], rtol=0.05)
    assert isinstance(noise.noises[2], ScaledActionNoise) and noise.noises[2].scale == 3.0
    assert default_explorer_noise_scales(1) == [1.0]
    np.testing.assert_allclose(default_explorer_noise_scales(3), [0.5, 1.0, 2.0])


@pytest.mark.slow
def test_aeddpg_explorers_and_episodic_memory():
    env = make_vec_env("Pendulum-v1", n_envs=2, seed=0)
    model = AEDDPG("MlpPolicy", env, **tiny_kwargs(AEDDPG, explorer_noise_scales=[0.5, 2.0], episodic_return_quantile=0.5))
    model.learn(2_000)
    assert isinstance(model.action_noise, ExplorerActionNoise) and model.action_noise.scales == [0.5, 2.0]
    sizes = model.replay_buffer.memory_sizes()
    assert sizes["explorer"] == 2_000 and sizes["genetic"] == 0
    # 10 episodes of 200 steps: the first is kept, then only those at or above the running median.
    assert sizes["episodic"] % 200 == 0 and 200 <= sizes["episodic"] < 2_000
    assert model.replay_buffer.batch_composition(100) == {"explorer": 90, "episodic": 10, "genetic": 0}


def test_episodes_stay_intact_across_learn_calls():
    model = AEDDPG("MlpPolicy", "Pendulum-v1", **tiny_kwargs(AEDDPG))
    model.learn(150)  # stops in the middle of the first 200-step episode
    model.learn(200, reset_num_timesteps=True)  # SB3 resets the env: that episode ends unfinished
    episodic = model.replay_buffer.episodic
    # The one complete episode is the second learn's: 200 transitions from its reset, not 150 + 200 spliced.
    assert episodic.size() == 200
    assert model.replay_buffer.recent_episode_returns.maxlen and len(model.replay_buffer.recent_episode_returns) == 1
    first = episodic.observations[0, 0]
    np.testing.assert_array_equal(episodic.next_observations[:199, 0], episodic.observations[1:200, 0])
    assert not np.array_equal(first, model.replay_buffer.observations[0, 0])  # not the first learn's first step


def test_episode_continues_when_learn_continues():
    model = AEDDPG("MlpPolicy", "Pendulum-v1", **tiny_kwargs(AEDDPG))
    model.learn(150)
    model.learn(100, reset_num_timesteps=False)  # no reset: the episode goes on and ends at step 200
    assert model.replay_buffer.episodic.size() == 200
