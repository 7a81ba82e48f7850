import pickle

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import assert_warned_at_caller, tiny_kwargs
from gymnasium import spaces

from sb3_xddpg import XDDPG, SplitReplayBuffer
from sb3_xddpg.common.evaluation import Transitions

OBS = spaces.Box(-10, 10, (3,), np.float32)
ACT = spaces.Box(-1, 1, (2,), np.float32)


def transitions(n, reward):
    return Transitions(
        np.full((n, 3), reward, np.float32),
        np.full((n, 3), reward, np.float32),
        np.zeros((n, 2), np.float32),
        np.full(n, reward, np.float32),
        np.zeros(n, np.float32),
        np.zeros(n, np.float32),
        np.zeros(n, np.int64),
    )


def explorer_step(buffer, reward, done):
    n = buffer.n_envs
    obs = np.zeros((n, 3), np.float32)
    buffer.add(obs, obs, np.zeros((n, 2), np.float32), np.full(n, reward, np.float32), np.full(n, done), [{}] * n)


def filled_buffer(genetic_fraction=0.3, episodic_fraction=0.2, n_envs=2):
    buffer = SplitReplayBuffer(
        1_000,
        OBS,
        ACT,
        device="cpu",
        n_envs=n_envs,
        genetic_buffer_size=500,
        genetic_fraction=genetic_fraction,
        episodic_buffer_size=500,
        episodic_fraction=episodic_fraction,
        episodic_return_quantile=0.0,
    )
    for _ in range(20):
        explorer_step(buffer, 1.0, done=False)
    explorer_step(buffer, 1.0, done=True)  # closes one episode per explorer: both kept (quantile 0)
    buffer.add_genetic(transitions(50, 7.0))
    return buffer


def test_memories_receive_their_own_transitions():
    buffer = filled_buffer()
    sizes = buffer.memory_sizes()
    assert sizes == {"explorer": 42, "episodic": 42, "genetic": 50}
    assert np.all(buffer.genetic.rewards[:50] == 7.0)
    assert np.all(buffer.rewards[:21] == 1.0)


@pytest.mark.parametrize("genetic_fraction, episodic_fraction", [(0.3, 0.2), (0.5, 0.0), (0.0, 0.25), (1.0, 0.0)])
def test_sampled_batch_respects_the_fractions(genetic_fraction, episodic_fraction):
    buffer = filled_buffer(genetic_fraction, episodic_fraction)
    # Tag the episodic memory so its rows are recognisable in the batch.
    buffer.episodic.rewards[:] = 3.0
    batch = buffer.sample(200)
    rewards = batch.rewards.flatten()
    assert len(rewards) == 200
    assert int((rewards == 7.0).sum()) == round(200 * genetic_fraction)
    assert int((rewards == 3.0).sum()) == round(200 * episodic_fraction)
    assert int((rewards == 1.0).sum()) == 200 - round(200 * genetic_fraction) - round(200 * episodic_fraction)


def test_a_batch_joined_before_it_becomes_tensors_is_the_memories_batches_joined(monkeypatch):
    # sample joins the memories' rows as arrays; the samples of each memory (SB3's sample), joined, are the reference.
    buffer = filled_buffer()
    for memory in (buffer, buffer.episodic, buffer.genetic):
        memory.rewards[:] = np.random.default_rng(0).random(memory.rewards.shape)
        memory.timeouts[::3] = 1.0
    np.random.seed(1)
    joined = [buffer.sample(64) for _ in range(5)]
    state = np.random.get_state()[1].copy()
    monkeypatch.setattr(buffer, "_draws_as_sb3", lambda memory: False)
    np.random.seed(1)
    reference = [buffer.sample(64) for _ in range(5)]
    assert np.array_equal(np.random.get_state()[1], state)  # the same random draws
    for batch, expected in zip(joined, reference, strict=True):
        for value, wanted in zip(batch, expected, strict=True):
            assert (value is None and wanted is None) or (value.dtype == wanted.dtype and th.equal(value, wanted))


def test_empty_memories_give_their_share_to_the_others():
    buffer = SplitReplayBuffer(
        100, OBS, ACT, device="cpu", genetic_fraction=0.5, episodic_buffer_size=10, episodic_fraction=0.2
    )
    with pytest.raises(ValueError, match="empty"):
        buffer.sample(10)
    explorer_step(buffer, 1.0, done=False)
    assert buffer.batch_composition(10) == {"explorer": 10, "episodic": 0, "genetic": 0}
    buffer.add_genetic(transitions(5, 7.0))
    assert buffer.batch_composition(10) == {"explorer": 4, "episodic": 0, "genetic": 6}
    batch = buffer.sample(64)
    assert batch.observations.shape == (64, 3)


def test_episodic_memory_keeps_high_return_episodes_only():
    buffer = SplitReplayBuffer(
        1_000, OBS, ACT, device="cpu", episodic_buffer_size=500, episodic_fraction=0.1, episodic_return_quantile=0.5
    )
    for episode_return in [5.0, 1.0, 10.0, 2.0]:
        for step in range(5):
            explorer_step(buffer, episode_return / 5, done=step == 4)
    # Kept: the first (no history), 10 (>= median of [5, 1]); dropped: 1 (< 5) and 2 (< median of [5, 1, 10]).
    assert buffer.memory_sizes()["episodic"] == 10
    kept = buffer.episodic.rewards[:10, 0] * 5
    assert np.allclose(sorted(set(kept.round(4))), [5.0, 10.0])


def test_genetic_memory_wraps_around():
    buffer = SplitReplayBuffer(100, OBS, ACT, device="cpu", genetic_buffer_size=30)
    buffer.add_genetic(transitions(25, 1.0))
    buffer.add_genetic(transitions(10, 2.0))
    assert buffer.genetic.full and buffer.genetic.pos == 5
    assert np.all(buffer.genetic.rewards[:5, 0] == 2.0) and np.all(buffer.genetic.rewards[25:30, 0] == 2.0)
    buffer.add_genetic(transitions(40, 3.0))  # more than the capacity: the newest 30 are kept
    assert np.all(buffer.genetic.rewards == 3.0)


def test_pickle_and_device_move(tmp_path):
    buffer = filled_buffer()
    restored = pickle.loads(pickle.dumps(buffer))
    assert restored.memory_sizes() == buffer.memory_sizes()
    restored.device = "cpu"
    assert restored.genetic.device == th.device("cpu") and restored.episodic.device == th.device("cpu")
    assert restored.sample(16).observations.device == th.device("cpu")


@pytest.mark.parametrize(
    "kwargs, parameter",
    [
        (dict(genetic_fraction=1.5), "genetic_fraction"),
        (dict(genetic_fraction=-0.1), "genetic_fraction"),
        (dict(episodic_buffer_size=10, episodic_fraction=2.0), "episodic_fraction"),
        (dict(genetic_fraction=0.7, episodic_buffer_size=10, episodic_fraction=0.5), "genetic_fraction \\+ episodic_fraction"),
        (dict(genetic_buffer_size=0, genetic_fraction=0.2), "genetic_fraction"),
        (dict(episodic_fraction=0.2), "episodic_fraction"),
        (dict(genetic_buffer_size=-1), "genetic_buffer_size"),
        (dict(optimize_memory_usage=True), "optimize_memory_usage"),
        (dict(episodic_return_quantile=1.2), "episodic_return_quantile"),
    ],
)
def test_bad_buffer_settings(kwargs, parameter):
    with pytest.raises(ValueError, match=parameter):
        SplitReplayBuffer(100, OBS, ACT, device="cpu", **kwargs)


def unbounded_episodic_rows(episodes, capacity, quantile):
    """
    What the episodic memory holds under the rule without a bound on open episodes: every transition of an episode
    held until it ends, the kept episodes appended, the newest ``capacity`` rows kept.

    :param episodes: Rewards of each explorer episode, in the order they end
    :param capacity: Episodic memory capacity
    :param quantile: Return quantile an episode must reach
    :return: The rewards of the episodic memory, oldest first
    """
    history, rows = [], []
    for rewards in episodes:
        episode_return = float(sum(rewards))
        if not history or episode_return >= np.quantile(np.asarray(history), quantile):
            rows.extend(rewards)
        history.append(episode_return)
    return np.asarray(rows[-capacity:], dtype=np.float32)


def test_episodic_memory_is_what_the_unbounded_rule_gives():
    # Episodes shorter and longer than the 8-row episodic memory, kept and dropped; each reward is unique to its step.
    capacity, quantile = 8, 0.5
    lengths = [3, 12, 5, 20, 8, 9, 2, 15, 3]
    offsets = [5, 1, 8, 2, 9, 0, 7, 3, 30]
    rng = np.random.default_rng(0)
    episodes = [(rng.normal(size=n) + offset).astype(np.float32).tolist() for n, offset in zip(lengths, offsets, strict=True)]
    buffer = SplitReplayBuffer(
        1_000,
        OBS,
        ACT,
        device="cpu",
        episodic_buffer_size=capacity,
        episodic_fraction=0.2,
        episodic_return_quantile=quantile,
    )
    episodic = buffer.episodic
    for k, rewards in enumerate(episodes):
        for t, reward in enumerate(rewards):
            obs = np.full((1, 3), reward, np.float32)
            done = np.array([t == len(rewards) - 1])
            buffer.add(obs, obs, np.zeros((1, 2), np.float32), np.array([reward], np.float32), done, [{}])
        expected = unbounded_episodic_rows(episodes[: k + 1], capacity, quantile)
        order = (episodic.pos + np.arange(capacity)) % capacity if episodic.full else np.arange(episodic.pos)
        assert np.array_equal(episodic.rewards[order, 0], expected)
        assert np.array_equal(episodic.observations[order, 0, 0], expected)
    assert list(buffer.recent_episode_returns) == [float(sum(rewards)) for rewards in episodes]


@pytest.mark.slow
def test_an_endless_explorer_episode_takes_bounded_memory(tmp_path):
    from gymnasium.envs.classic_control import PendulumEnv

    from sb3_xddpg import AEDDPG

    # PendulumEnv built directly has no TimeLimit: the explorer's episode never ends.
    model = AEDDPG(
        "MlpPolicy",
        PendulumEnv(),
        buffer_size=100,
        episodic_buffer_size=50,
        episodic_fraction=0.2,
        learning_starts=1_000,
        batch_size=16,
        policy_kwargs=dict(net_arch=[8]),
        seed=0,
    )
    model.learn(600)
    buffer = model.replay_buffer
    assert len(buffer._open_episodes[0]) == 50
    assert buffer._open_returns[0] < 0  # the running return of all 600 steps (Pendulum's rewards are negative)
    small = tmp_path / "small.pkl"
    model.save_replay_buffer(small)
    model.learn(1_400, reset_num_timesteps=False)
    assert len(buffer._open_episodes[0]) == 50
    large = tmp_path / "large.pkl"
    model.save_replay_buffer(large)
    assert large.stat().st_size < 1.05 * small.stat().st_size


def test_a_buffer_pickled_with_unbounded_open_episodes_loads_bounded():
    buffer = SplitReplayBuffer(100, OBS, ACT, device="cpu", episodic_buffer_size=4, episodic_fraction=0.2)
    state = dict(buffer.__dict__)
    # The open episode as earlier versions kept it: every transition in a list, no running return.
    obs = np.zeros(3, np.float32)
    state["_open_episodes"] = [[(obs, obs, np.zeros(2, np.float32), 1.0, 0.0, 0.0)] * 6]
    del state["_open_returns"]
    restored = SplitReplayBuffer.__new__(SplitReplayBuffer)
    restored.__setstate__(state)
    assert len(restored._open_episodes[0]) == 4 and restored._open_returns == [6.0]
    explorer_step(restored, 1.0, done=True)
    assert restored.memory_sizes()["episodic"] == 4 and list(restored.recent_episode_returns) == [7.0]


class NanReward(gym.Wrapper):
    """An env whose every reward is NaN."""

    def step(self, action):
        obs, _, terminated, truncated, info = self.env.step(action)
        return obs, float("nan"), terminated, truncated, info


def test_sampling_memories_emptied_by_non_finite_rewards_says_why():
    # Every explorer transition before learning_starts is dropped: the first gradient step finds the memories empty.
    model = XDDPG("MlpPolicy", NanReward(gym.make("Pendulum-v1")), population_env="Pendulum-v1", **tiny_kwargs(XDDPG))
    with pytest.warns(RuntimeWarning, match="NaN or infinite rewards") as record, pytest.raises(ValueError) as error:
        model.learn(300)
    assert_warned_at_caller(record, "NaN or infinite rewards")
    dropped = model.replay_buffer.n_non_finite["explorer"]
    assert dropped > 0 and model.replay_buffer.non_finite_fields == {"rewards"}
    message = str(error.value)
    assert f"dropped as non-finite: {dropped} transition(s) held NaN or infinite rewards" in message
    assert "VecCheckNan" in message


def test_sampling_memories_emptied_by_non_finite_observations_names_them():
    buffer = SplitReplayBuffer(100, OBS, ACT, device="cpu", genetic_fraction=0.5)
    with pytest.raises(ValueError, match="no memory holds a transition yet"):
        buffer.sample(4)
    with pytest.warns(RuntimeWarning, match="observations, next observations or rewards"):
        buffer.add_genetic(transitions(5, float("inf")))
    with pytest.raises(ValueError, match=r"5 transition\(s\) held NaN or infinite observations, next observations or rewards"):
        buffer.sample(4)


@pytest.mark.parametrize(
    "memory, non_finite, source",
    [
        ("explorer", "actions", r"so the learner's actor gave them: its training diverged \(lower learning_rate"),
        ("genetic", "actions", r"so an individual's actor gave them: .*lower guided_learning_rate"),
        ("explorer", "observations", "VecCheckNan"),
        ("genetic", "observations", "VecCheckNan"),
    ],
)
def test_the_non_finite_warning_names_the_actor_when_only_the_actions_were_non_finite(memory, non_finite, source):
    buffer = SplitReplayBuffer(100, OBS, ACT, device="cpu", n_envs=2, genetic_fraction=0.5)
    rows = transitions(2, 1.0)
    getattr(rows, non_finite)[1] = np.nan
    with pytest.warns(RuntimeWarning, match=source) as record:
        if memory == "explorer":
            buffer.add(rows.observations, rows.next_observations, rows.actions, rows.rewards, rows.dones, [{}] * 2)
        else:
            buffer.add_genetic(rows)
    assert_warned_at_caller(record, source)
    assert buffer.n_non_finite[memory] == 1
