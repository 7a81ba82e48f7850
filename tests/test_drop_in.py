"""
XDDPG, AEDDPG and GA, and the TD3 versions XTD3 and AETD3, where SB3's DDPG and TD3 work: env instances without a
registered spec, image observations and VecEnv observation wrappers, multi-dimensional and float64 action spaces,
set_env, policy-only save / load.
"""

import threading

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import OUTPUT_TOLERANCE, RETURN_TOLERANCE
from gymnasium import spaces
from stable_baselines3 import HerReplayBuffer
from stable_baselines3.common.envs import FakeImageEnv, IdentityEnvBox
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecFrameStack, VecNormalize, VecTransposeImage
from stable_baselines3.td3.policies import TD3Policy

from sb3_xddpg import AEDDPG, AETD3, GA, XDDPG, XTD3, DictSplitReplayBuffer, SplitReplayBuffer
from sb3_xddpg.common.checks import UnsupportedSpaceError
from sb3_xddpg.common.evaluation import ObservationNormalizer
from sb3_xddpg.common.evaluation.envs import population_env_factory
from sb3_xddpg.common.evolution import EvolutionaryAlgorithm
from sb3_xddpg.common.population import StackedActor, actor_to_vector
from sb3_xddpg.ga.policies import GAPolicy

MODEL_CLASSES = [GA, AEDDPG, XDDPG]
POPULATION_CLASSES = [GA, XDDPG]
# The TD3 versions run every line the DDPG ones run but their learner's update (twin critics, a delayed actor,
# smoothed targets). XTD3, which runs AETD3's code too, takes the cases where the learner's networks meet dicts and
# action shapes, and the save round trips (images among them); AETD3 the action shapes and the checks.
LEARNER_CASES = [*MODEL_CLASSES, XTD3]
ALL_CLASSES = [*MODEL_CLASSES, AETD3, XTD3]


def has_population(model_class):
    return issubclass(model_class, EvolutionaryAlgorithm)


def small(model_class, **overrides):
    """Tiny settings for 20-step episodes: populations of 3, one episode each."""
    kwargs = dict(policy_kwargs=dict(net_arch=[8]), seed=0)
    if model_class is not GA:
        kwargs.update(learning_starts=40, buffer_size=2_000, batch_size=16, episodic_buffer_size=500)
    if has_population(model_class):
        kwargs.update(population_size=3, n_eval_episodes=1, n_champion_candidates=1, champion_eval_episodes=1)
        kwargs.update(evaluator="in_process")
    if issubclass(model_class, XTD3):
        kwargs.update(generation_freq=60)
    kwargs.update(overrides)
    return kwargs


class BoxEnv(gym.Env):
    """A custom env, never registered: observations in [-1, 1]^3, actions of any shape and float type, 20 steps."""

    def __init__(self, action_shape=(1,), action_dtype=np.float32, ep_length=20):
        self.observation_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, action_shape, action_dtype)
        self.ep_length = ep_length
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.np_random.uniform(-1, 1, 3).astype(np.float32), {}

    def step(self, action):
        assert action.shape == self.action_space.shape, action.shape
        assert action.dtype == self.action_space.dtype, action.dtype
        self.t += 1
        reward = -float(np.sum(np.square(action - 0.5)))
        return self.np_random.uniform(-1, 1, 3).astype(np.float32), reward, False, self.t >= self.ep_length, {}


class LockedEnv(BoxEnv):
    """An env that cannot be pickled (it holds a lock) and has no spec."""

    def __init__(self):
        super().__init__()
        self.lock = threading.Lock()


def dict_env(ep_length=20):
    """A Dict-observation env (its class made here, so that cloudpickle sends it by value to worker processes)."""

    class DictEnv(BoxEnv):
        def __init__(self):
            super().__init__(action_shape=(2,), ep_length=ep_length)
            self.observation_space = spaces.Dict(
                {"position": spaces.Box(-1.0, 1.0, (3,), np.float32), "goal": spaces.Box(0.0, 5.0, (2,), np.float32)}
            )

        def _observation(self):
            return {"position": self.np_random.uniform(-1, 1, 3).astype(np.float32), "goal": self.goal}

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            self.goal = self.np_random.uniform(0, 5, 2).astype(np.float32)
            return self._observation(), {}

        def step(self, action):
            _, reward, terminated, truncated, info = super().step(action)
            return self._observation(), reward - float(np.sum(self.goal)), terminated, truncated, info

    return DictEnv()


def discrete_dict_env(ep_length=20, image=False):
    """
    A Dict-observation env with Discrete, MultiDiscrete and MultiBinary keys beside a Box vector (and a uint8 image
    if ``image``); the reward depends on every key, so that returns tell what an actor saw.
    """

    class DiscreteDictEnv(BoxEnv):
        def __init__(self):
            super().__init__(action_shape=(2,), ep_length=ep_length)
            keys = {
                "discrete": spaces.Discrete(4),
                "multi_discrete": spaces.MultiDiscrete([3, 2]),
                "multi_binary": spaces.MultiBinary(3),
                "vector": spaces.Box(-1.0, 1.0, (3,), np.float32),
            }
            if image:
                keys["image"] = spaces.Box(0, 255, (36, 36, 1), np.uint8)
            self.observation_space = spaces.Dict(keys)

        def _observation(self):
            self.last = {key: space.sample() for key, space in self.observation_space.spaces.items()}
            return self.last

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            self.observation_space.seed(int(self.np_random.integers(2**31)))
            return self._observation(), {}

        def step(self, action):
            obs = self.last
            target = np.array([obs["discrete"] / 3 - 0.5 + obs["multi_discrete"][0] / 4, obs["multi_binary"].mean()])
            target[1] += obs["multi_discrete"][1] / 4 + obs["vector"][0] / 4
            _, _, terminated, truncated, info = super().step(action)
            reward = -float(np.sum(np.square(action - target)))
            return self._observation(), reward, terminated, truncated, info

    return DiscreteDictEnv()


def image_env():
    return FakeImageEnv(screen_height=36, screen_width=36, n_channels=3, discrete=False)


def cnn_kwargs(model_class):
    return small(model_class, policy_kwargs=dict(net_arch=[8], features_extractor_kwargs=dict(features_dim=16)))


def population_returns(model, params, seeds):
    """Returns of ``params`` in the model's population envs, one episode per seed."""
    rollout = model.population_evaluator.evaluate(
        params[None].repeat(1, 1), np.asarray([seeds]), ObservationNormalizer.from_model(model), collect_transitions=False
    )
    return rollout.returns[0]


def predict_returns(model, actor, venv, seeds):
    """Reference: ``actor.predict`` on the learner's own VecEnv stack, one episode per seed."""
    returns = []
    for seed in seeds:
        venv.seed(int(seed))
        obs = venv.reset()
        total, done = 0.0, False
        while not done:
            action, _ = actor.predict(obs, deterministic=True)
            obs, reward, dones, _ = venv.step(action)
            total += float(reward[0])
            done = bool(dones[0])
        returns.append(total)
    return np.asarray(returns)


@pytest.mark.parametrize("model_class", MODEL_CLASSES)
def test_env_instance_without_spec(model_class):
    env = IdentityEnvBox(ep_length=20)
    assert env.spec is None
    model = model_class("MlpPolicy", env, **small(model_class)).learn(300)
    # The budget rule: GA ends within one step per evaluation episode of the budget; the others end at it.
    if model_class is GA:
        assert 0.95 * 300 <= model.num_timesteps <= 300
    else:
        assert model.num_timesteps == 300
    if has_population(model_class):
        assert model.generation >= 1
        # The copies play the training env's episodes: 20 steps each.
        assert set(model.run_generation().rollout.lengths.ravel()) == {20}


@pytest.mark.parametrize("model_class", POPULATION_CLASSES)
def test_copies_keep_wrappers_and_leave_the_monitor_out(tmp_path, model_class):
    # A user's wrapper (not in any spec) must reach the copies; the Monitor (with its log file) must not.
    def make():
        return gym.wrappers.TimeLimit(Monitor(BoxEnv(ep_length=50), str(tmp_path / "train")), max_episode_steps=15)

    venv = DummyVecEnv([make])
    model = model_class("MlpPolicy", venv, **small(model_class)).learn(300)
    assert model.generation >= 1
    # The TimeLimit was copied: a generation the budget does not cut plays 15-step episodes.
    assert set(model.run_generation().rollout.lengths.ravel()) == {15}
    with open(tmp_path / "train.monitor.csv") as file:
        rows = len(file.readlines()) - 2  # two header lines
    training_monitor = venv.envs[0].env
    assert isinstance(training_monitor, Monitor)
    assert rows == len(training_monitor.get_episode_rewards())  # explorer episodes only
    if model_class is GA:
        assert rows == 0  # the GA never steps its training env
    env = population_env_factory(None, venv)()
    wrapper = env
    while isinstance(wrapper, gym.Wrapper):
        assert not isinstance(wrapper, Monitor)
        wrapper = wrapper.env


def test_env_that_can_be_neither_copied_nor_rebuilt_is_named():
    with pytest.raises(ValueError, match=r"cannot be pickled.*pass population_env="):
        XDDPG("MlpPolicy", LockedEnv(), **small(XDDPG))
    # Given population_env, the same env works.
    model = XDDPG("MlpPolicy", LockedEnv(), population_env=BoxEnv, **small(XDDPG)).learn(300)
    assert model.generation >= 1


@pytest.mark.slow
def test_subprocess_envs_are_rebuilt_from_their_spec_or_named():
    with pytest.raises(ValueError, match=r"other processes \(SubprocVecEnv\).*pass population_env="):
        GA("MlpPolicy", SubprocVecEnv([lambda: IdentityEnvBox(ep_length=20)]), **small(GA))
    venv = SubprocVecEnv([lambda: gym.make("Pendulum-v1")])
    try:
        model = GA("MlpPolicy", venv, **small(GA)).learn(600)
        assert set(model.last_generation.rollout.lengths.ravel()) == {200}
    finally:
        venv.close()


@pytest.mark.slow
@pytest.mark.parametrize("model_class", MODEL_CLASSES)
def test_image_observations(model_class):
    model = model_class("CnnPolicy", image_env(), **cnn_kwargs(model_class)).learn(200)
    assert model.observation_space.shape == (3, 36, 36)  # SB3 transposed it: so must the population
    if has_population(model_class):
        assert model.generation >= 1
    if issubclass(model_class, XTD3):
        genetic = model.replay_buffer.genetic
        assert genetic.size() > 0 and genetic.observations.dtype == np.uint8
        assert genetic.observations[: genetic.size()].any()


@pytest.mark.parametrize("model_class", POPULATION_CLASSES)
def test_population_sees_images_as_the_learner(model_class):
    model = model_class("CnnPolicy", image_env(), **cnn_kwargs(model_class))
    actor = model.individual(model.population[0])
    seeds = [3, 4]
    expected = predict_returns(model, actor, model.env, seeds)
    np.testing.assert_allclose(population_returns(model, model.population[0], seeds), expected, **RETURN_TOLERANCE)


def test_batched_forward_scales_images_as_the_actor():
    # An MlpPolicy on images: the stacked forward pass must preprocess (uint8 / 255) as SB3's actor does.
    model = GA("MlpPolicy", image_env(), **small(GA))
    actor = model.individual(model.population[0])
    stacked = StackedActor(actor)
    assert stacked.stackable
    obs = np.stack([model.observation_space.sample() for _ in range(4)])
    batched = stacked.forward(stacked.stack(model.population[:1]), obs[None])
    with th.no_grad():
        expected = actor(th.as_tensor(obs)).numpy()
    np.testing.assert_allclose(batched[0], expected, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("model_class", POPULATION_CLASSES)
def test_population_sees_stacked_frames_as_the_learner(model_class):
    def make():
        return VecFrameStack(DummyVecEnv([lambda: BoxEnv(ep_length=20)]), n_stack=3)

    model = model_class("MlpPolicy", make(), **small(model_class))
    assert model.observation_space.shape == (9,)
    actor = model.individual(model.population[1])
    seeds = [5, 6, 7]
    expected = predict_returns(model, actor, make(), seeds)
    np.testing.assert_allclose(population_returns(model, model.population[1], seeds), expected, **RETURN_TOLERANCE)
    model.learn(200)
    assert model.generation >= 1


def test_frame_stack_above_vec_normalize_is_refused_with_the_fix():
    venv = VecFrameStack(VecNormalize(DummyVecEnv([lambda: BoxEnv()])), n_stack=2)
    with pytest.raises(ValueError, match=r"VecFrameStack wraps a VecNormalize.*VecNormalize\(VecFrameStack\(venv\)\)"):
        XDDPG("MlpPolicy", venv, **small(XDDPG))
    # The other order works, statistics frozen as in every evaluation.
    XDDPG("MlpPolicy", VecNormalize(VecFrameStack(DummyVecEnv([lambda: BoxEnv()]), n_stack=2)), **small(XDDPG)).learn(150)


@pytest.mark.parametrize("model_class", LEARNER_CASES)
def test_dict_observations(model_class):
    model = model_class("MultiInputPolicy", dict_env(), **small(model_class)).learn(300)
    if has_population(model_class):
        assert model.generation >= 1
    if model_class is not GA:
        buffer = model.replay_buffer
        assert isinstance(buffer, DictSplitReplayBuffer)
        sizes = buffer.memory_sizes()
        assert sizes["explorer"] > 0 and sizes["episodic"] > 0
        batch = buffer.sample(16)
        assert set(batch.observations) == {"position", "goal"} and batch.observations["goal"].shape == (16, 2)
    if issubclass(model_class, XTD3):
        genetic = model.replay_buffer.genetic
        goals = genetic.observations["goal"][: genetic.size(), 0]
        assert genetic.size() > 0 and (goals > 0).all()  # real observations, not the zeros of an empty row


@pytest.mark.parametrize("model_class", POPULATION_CLASSES)
def test_population_sees_normalized_dicts_as_the_learner(model_class):
    venv = VecNormalize(DummyVecEnv([dict_env]), norm_obs_keys=["goal"])
    model = model_class("MultiInputPolicy", venv, **small(model_class))
    model.learn(200)  # statistics move away from their start
    assert not np.allclose(venv.obs_rms["goal"].mean, 0.0)
    reference = VecNormalize(DummyVecEnv([dict_env]), norm_obs_keys=["goal"], training=False, norm_reward=False)
    reference.obs_rms = {key: rms.copy() for key, rms in venv.obs_rms.items()}
    actor = model.individual(model.population[0])
    seeds = [8, 9]
    expected = predict_returns(model, actor, reference, seeds)
    np.testing.assert_allclose(population_returns(model, model.population[0], seeds), expected, **RETURN_TOLERANCE)


DISCRETE_KEYS = {"discrete": (1,), "multi_discrete": (2,), "multi_binary": (3,)}


@pytest.mark.slow
@pytest.mark.parametrize("normalize", [False, True], ids=["raw", "vec_normalize"])
@pytest.mark.parametrize("model_class", MODEL_CLASSES)
def test_dict_observations_with_discrete_keys(model_class, normalize):
    def make():
        return discrete_dict_env(image=True)

    # VecNormalize normalizes Box keys only: SB3 asks for norm_obs_keys with a Dict of other spaces. It wraps the
    # image transposition (SB3's DDPG fails with VecTransposeImage above VecNormalize, the package refuses it).
    venv = VecTransposeImage(DummyVecEnv([make]))
    if normalize:
        venv = VecNormalize(venv, norm_obs_keys=["vector"])
    policy_kwargs = dict(net_arch=[8], features_extractor_kwargs=dict(cnn_output_dim=8))
    model = model_class("MultiInputPolicy", venv, **small(model_class, policy_kwargs=policy_kwargs)).learn(300)
    if model_class is not GA:
        buffer = model.replay_buffer
        memories = {"explorer": buffer, "episodic": buffer.episodic}
        if issubclass(model_class, XTD3):
            memories["genetic"] = buffer.genetic
        # Every memory stores each key as SB3's DictReplayBuffer does (get_obs_shape, the space's dtype), with the
        # values the env gave.
        for name, memory in memories.items():
            size = memory.size()
            assert size > 0, name
            for key, shape in DISCRETE_KEYS.items():
                space = model.observation_space[key]
                stored = memory.observations[key]
                assert stored.shape == (memory.buffer_size, 1, *shape) and stored.dtype == space.dtype, (name, key)
                values = stored[:size, 0]
                assert values.any() and all(space.contains(value.reshape(space.shape)) for value in values), (name, key)
        batch = buffer.sample(16)
        assert batch.observations["discrete"].shape == (16, 1) and batch.observations["multi_binary"].shape == (16, 3)
    if not has_population(model_class):
        return
    assert model.generation >= 1
    # The population acts as predict does on the learner's VecEnv stack (its VecNormalize statistics frozen).
    reference = VecTransposeImage(DummyVecEnv([make]))
    if normalize:
        reference = VecNormalize(reference, norm_obs_keys=["vector"], training=False, norm_reward=False)
        reference.obs_rms = {key: rms.copy() for key, rms in venv.obs_rms.items()}
        assert not np.allclose(reference.obs_rms["vector"].var, 1.0)  # statistics that normalize
    actor = model.individual(model.population[0])
    seeds = [8, 9]
    expected = predict_returns(model, actor, reference, seeds)
    np.testing.assert_allclose(population_returns(model, model.population[0], seeds), expected, **RETURN_TOLERANCE)


@pytest.mark.slow
@pytest.mark.parametrize("space", [spaces.Discrete(5), spaces.MultiDiscrete([3, 4]), spaces.MultiBinary(4)], ids=str)
@pytest.mark.parametrize("model_class", MODEL_CLASSES)
def test_discrete_observation_spaces(model_class, space):
    class DiscreteEnv(BoxEnv):
        def __init__(self):
            super().__init__()
            self.observation_space = space

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            self.observation_space.seed(seed)
            return self.observation_space.sample(), {}

        def step(self, action):
            _, reward, terminated, truncated, info = super().step(action)
            return self.observation_space.sample(), reward, terminated, truncated, info

    model = model_class("MlpPolicy", DiscreteEnv(), **small(model_class)).learn(300)
    if has_population(model_class):
        assert model.generation >= 1
    if model_class is not GA:
        for memory in (model.replay_buffer, model.replay_buffer.episodic):
            assert memory.size() > 0 and memory.observations[: memory.size()].any()


@pytest.mark.slow
def test_dict_observations_in_worker_processes_equal_in_process():
    kwargs = small(GA, population_size=4, n_eval_episodes=2)
    del kwargs["evaluator"]
    reference = GA("MultiInputPolicy", dict_env(), evaluator="in_process", **kwargs).learn(400)
    model = GA("MultiInputPolicy", dict_env(), evaluator="processes", n_eval_workers=2, **kwargs)
    try:
        model.learn(400)
        assert model.generation == reference.generation >= 2
        np.testing.assert_allclose(model.last_generation.fitness, reference.last_generation.fitness, **RETURN_TOLERANCE)
        np.testing.assert_array_equal(model.population, reference.population)
    finally:
        model.close_population_evaluator()


def test_a_split_buffer_for_the_wrong_space_is_refused_with_the_right_one():
    with pytest.raises(ValueError, match="SplitReplayBuffer does not store Dict observations: use DictSplitReplayBuffer"):
        XDDPG("MultiInputPolicy", dict_env(), replay_buffer_class=SplitReplayBuffer, **small(XDDPG))


@pytest.mark.parametrize("model_class", ALL_CLASSES)
def test_multi_dimensional_actions(model_class):
    model = model_class("MlpPolicy", BoxEnv(action_shape=(2, 2)), **small(model_class)).learn(300)
    action, _ = model.predict(np.zeros(3, dtype=np.float32), deterministic=True)
    assert action.shape == (2, 2)
    if has_population(model_class):
        assert model.generation >= 1
        assert model.champion.predict(np.zeros(3, dtype=np.float32))[0].shape == (2, 2)
    if issubclass(model_class, XTD3):
        # The genetic memory holds the actions the rollouts took, flat as SB3's buffers store them.
        genetic = model.replay_buffer.genetic
        actions = genetic.actions[: genetic.size(), 0]
        assert actions.shape[1] == 4 and np.abs(actions).max() <= 1.0


@pytest.mark.parametrize("model_class", POPULATION_CLASSES)
def test_population_acts_as_predict_with_float64_actions(model_class):
    model = model_class("MlpPolicy", BoxEnv(action_shape=(2,), action_dtype=np.float64), **small(model_class))
    seeds = [1, 2]
    expected = predict_returns(
        model, model.individual(model.population[2]), DummyVecEnv([lambda: BoxEnv((2,), np.float64)]), seeds
    )
    # BoxEnv asserts that every action it gets is float64 and of its shape; the returns are predict's.
    np.testing.assert_allclose(population_returns(model, model.population[2], seeds), expected, **RETURN_TOLERANCE)
    model.learn(200)


@pytest.mark.parametrize("model_class", POPULATION_CLASSES)
def test_set_env_moves_the_population_to_the_new_env(model_class):
    model = model_class("MlpPolicy", IdentityEnvBox(ep_length=20), **small(model_class)).learn(300)
    assert model.generation >= 1
    assert set(model.run_generation().rollout.lengths.ravel()) == {20}
    model.set_env(IdentityEnvBox(ep_length=30))
    model.learn(300, reset_num_timesteps=False)
    assert set(model.run_generation().rollout.lengths.ravel()) == {30}


def test_her_is_refused_with_the_reason():
    with pytest.raises(ValueError, match=r"HerReplayBuffer is not supported.*SplitReplayBuffer.*SB3's DDPG or TD3"):
        XDDPG("MlpPolicy", BoxEnv(), replay_buffer_class=HerReplayBuffer)


@pytest.mark.parametrize("model_class", ALL_CLASSES)
def test_unsupported_action_space_is_an_assertion_error_too(model_class):
    env = gym.make("CartPole-v1")
    for caught in (AssertionError, ValueError):
        with pytest.raises(caught, match=r"must be a gymnasium\.spaces\.Box"):
            model_class("MlpPolicy", env)
    with pytest.raises(UnsupportedSpaceError):
        model_class("MlpPolicy", env)


@pytest.mark.parametrize(
    ("model_class", "policy_class"),
    [(GA, GAPolicy), (AEDDPG, TD3Policy), (XDDPG, TD3Policy), (AETD3, TD3Policy), (XTD3, TD3Policy)],
)
def test_policy_only_save_load(tmp_path, model_class, policy_class):
    model = model_class("MlpPolicy", BoxEnv(action_shape=(2, 2)), **small(model_class))
    with th.no_grad():
        for param in model.policy.parameters():
            param.add_(th.randn_like(param))
    obs = np.random.default_rng(0).uniform(-1, 1, (4, 3)).astype(np.float32)
    model.policy.save(tmp_path / "policy.zip")
    loaded = policy_class.load(tmp_path / "policy.zip")
    assert isinstance(loaded, BasePolicy)
    np.testing.assert_allclose(
        loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0], **OUTPUT_TOLERANCE
    )


@pytest.mark.slow
@pytest.mark.parametrize("model_class", LEARNER_CASES)
@pytest.mark.parametrize("setup", ["instance", "image", "dict", "discrete_dict", "actions_2x2", "frame_stack"])
def test_save_load_round_trip(tmp_path, model_class, setup):
    policy, kwargs = "MlpPolicy", small(model_class)
    if setup == "instance":
        env = IdentityEnvBox(ep_length=20)
    elif setup == "image":
        env, policy, kwargs = image_env(), "CnnPolicy", cnn_kwargs(model_class)
    elif setup == "dict":
        env, policy = dict_env(), "MultiInputPolicy"
    elif setup == "discrete_dict":
        env, policy = discrete_dict_env(), "MultiInputPolicy"
    elif setup == "actions_2x2":
        env = BoxEnv(action_shape=(2, 2))
    else:
        env = VecFrameStack(DummyVecEnv([lambda: BoxEnv()]), n_stack=2)
    model = model_class(policy, env, **kwargs).learn(200)
    obs = model.observation_space.sample()
    obs = obs if isinstance(obs, dict) else obs[None]
    actions = model.predict(obs, deterministic=True)[0]
    model.save(tmp_path / "model.zip")
    if model_class is not GA:
        model.save_replay_buffer(tmp_path / "buffer.pkl")
    loaded = model_class.load(tmp_path / "model.zip", env=model.get_env())
    np.testing.assert_allclose(loaded.predict(obs, deterministic=True)[0], actions, **OUTPUT_TOLERANCE)
    if has_population(model_class):
        assert th.equal(loaded.population, model.population)
        assert th.equal(loaded.champion_params, model.champion_params)
        np.testing.assert_allclose(
            loaded.champion.predict(obs, deterministic=True)[0],
            model.champion.predict(obs, deterministic=True)[0],
            **OUTPUT_TOLERANCE,
        )
    if model_class is not GA:
        loaded.load_replay_buffer(tmp_path / "buffer.pkl")
        assert loaded.replay_buffer.memory_sizes() == model.replay_buffer.memory_sizes()
        pairs = [(model.replay_buffer, loaded.replay_buffer), (model.replay_buffer.episodic, loaded.replay_buffer.episodic)]
        if issubclass(model_class, XTD3):
            pairs.append((model.replay_buffer.genetic, loaded.replay_buffer.genetic))
        for ours, theirs in pairs:
            for field in ("observations", "next_observations", "actions", "rewards"):
                mine, other = getattr(ours, field), getattr(theirs, field)
                for key in mine if isinstance(mine, dict) else [None]:
                    expected = mine if key is None else mine[key]
                    np.testing.assert_array_equal(other if key is None else other[key], expected)
    loaded.learn(150, reset_num_timesteps=False)  # and it goes on learning there
    if has_population(model_class):
        assert actor_to_vector(loaded.individual(loaded.population[0])).shape == loaded.population[0].shape


def test_wrappers_with_running_statistics_are_refused_with_the_fix():
    from gymnasium.wrappers import FrameStackObservation, NormalizeObservation, NormalizeReward

    def pendulum():
        return gym.make("Pendulum-v1")

    # In the training env: each population env would update its own copy of the statistics.
    with pytest.raises(ValueError, match=r"training env is wrapped in gymnasium\.wrappers\.NormalizeObservation.*VecNormal"):
        XDDPG("MlpPolicy", NormalizeObservation(pendulum()), **small(XDDPG))
    with pytest.raises(ValueError, match=r"training env is wrapped in gymnasium\.wrappers\.NormalizeReward.*norm_obs=False"):
        GA("MlpPolicy", DummyVecEnv([lambda: NormalizeReward(Monitor(pendulum()))]), **small(GA))
    # In population_env, and in envs that live in other processes.
    with pytest.raises(ValueError, match=r"population_env=.* is wrapped in gymnasium\.wrappers\.NormalizeObservation"):
        GA("MlpPolicy", pendulum(), population_env=lambda: NormalizeObservation(pendulum()), **small(GA))
    venv = SubprocVecEnv([lambda: NormalizeObservation(pendulum())])
    try:
        with pytest.raises(ValueError, match=r"NormalizeObservation"):
            GA("MlpPolicy", venv, **small(GA))
    finally:
        venv.close()
    # set_env refuses it too, and the model keeps its env.
    model = XDDPG("MlpPolicy", pendulum(), **small(XDDPG))
    kept = model.get_env()
    with pytest.raises(ValueError, match=r"NormalizeObservation"):
        model.set_env(NormalizeObservation(pendulum()))
    assert model.get_env() is kept
    # AE-DDPG has no population: nothing to diverge from. A wrapper whose state ends with the episode is fine.
    AEDDPG("MlpPolicy", NormalizeObservation(pendulum()), **small(AEDDPG)).learn(60)
    stacked = XDDPG("MlpPolicy", FrameStackObservation(BoxEnv(), 2), **small(XDDPG)).learn(300)
    assert stacked.generation >= 1


@pytest.mark.parametrize("model_class", POPULATION_CLASSES)
def test_population_normalizes_as_the_learner_with_vec_normalize(model_class):
    # What the refusal of NormalizeObservation points to: the population sees the learner's statistics, frozen.
    venv = VecNormalize(DummyVecEnv([lambda: BoxEnv()]), norm_reward=False)
    model = model_class("MlpPolicy", venv, **small(model_class)).learn(200)
    assert model.generation >= 1
    assert not np.allclose(venv.obs_rms.var, 1.0)  # statistics that normalize
    reference = VecNormalize(DummyVecEnv([lambda: BoxEnv()]), training=False, norm_reward=False)
    reference.obs_rms = venv.obs_rms.copy()
    actor = model.individual(model.population[0])
    seeds = [3, 4]
    expected = predict_returns(model, actor, reference, seeds)
    np.testing.assert_allclose(population_returns(model, model.population[0], seeds), expected, **RETURN_TOLERANCE)


REWARD_SCALE = 1.0  # read by the wrapper of test_copying_the_env_leaves_the_users_classes_as_they_are


@pytest.mark.parametrize(
    "model_class, evaluator", [(GA, "in_process"), (XDDPG, "in_process"), (GA, "processes")], ids=["GA", "XDDPG", "GA-workers"]
)
def test_copying_the_env_leaves_the_users_classes_as_they_are(monkeypatch, model_class, evaluator):
    # Issue 32: the copies of the training env were unpickled in this process, and cloudpickle, unpickling a class
    # it had pickled by value, overwrote that class's methods with copies whose globals were frozen.

    # Made in a function, so that cloudpickle pickles it by value, as it pickles a class of a user's __main__.
    class Scaled(gym.Wrapper):
        def step(self, action):
            obs, reward, terminated, truncated, info = self.env.step(action)
            return obs, reward * REWARD_SCALE, terminated, truncated, info

    original_step = Scaled.step
    venv = DummyVecEnv([lambda: Monitor(Scaled(BoxEnv()))])
    settings = small(model_class, evaluator=evaluator) | ({"n_eval_workers": 1} if evaluator == "processes" else {})
    model = model_class("MlpPolicy", venv, **settings)
    try:
        model.learn(300)
        assert model.generation >= 1
        assert (model.last_generation.fitness < 0).all()  # the population played with the scale at 1
    finally:
        model.close_population_evaluator()
    monkeypatch.setitem(globals(), "REWARD_SCALE", 0.0)
    assert Scaled.step is original_step
    action = np.zeros(1, np.float32)
    for env in Scaled(BoxEnv()), population_env_factory(None, venv)():  # a new instance, and a new copy
        env.reset(seed=0)
        assert env.step(action)[1] == 0.0


@pytest.mark.slow
@pytest.mark.parametrize("evaluator", ["processes", "ray"])
def test_worker_sends_back_an_env_error_of_a_class_sent_by_value(evaluator):
    # A worker's error of a class cloudpickle sent by value (a class of the user's __main__) has no name there: it
    # comes back as its type's name and message, neither lost (pickle, which sends it, finds classes by name) nor
    # sent by value (Ray would, and unpickled here it would overwrite the user's class).
    import sys

    from sb3_xddpg.common.evaluation import EvaluationWorkerError, ProcessEvaluator, RayEvaluator

    ray = None
    if evaluator == "ray":
        ray = pytest.importorskip("ray", reason="Ray is not installed (pip install sb3-xddpg[ray])")

    class EnvError(RuntimeError):
        def __str__(self):
            return "boom from the env"

    class Failing(gym.Wrapper):
        def step(self, action):
            raise EnvError()

    original_str = EnvError.__str__
    if ray is not None:  # Ray's workers cannot import this test module: send it by value
        ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    try:
        venv = DummyVecEnv([lambda: Monitor(Failing(BoxEnv()))])
        model = GA("MlpPolicy", venv, **small(GA))
        # The env's function itself is sent (Ray sends it with its own cloudpickle, which then knows EnvError).
        env_fn, actor = (lambda: Failing(BoxEnv())), model.individual(model.population[0])
        if ray is None:
            population_evaluator = ProcessEvaluator(env_fn, actor, n_workers=1)
        else:
            ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
            population_evaluator = RayEvaluator(env_fn, actor, n_workers=1)
        try:
            expected = r"raised while evaluating individual 0 \(episode reset with seed 5\): EnvError: boom from the env"
            with pytest.raises(EvaluationWorkerError, match=expected):
                population_evaluator.evaluate(model.population[:1], np.array([[5]]), collect_transitions=False)
        finally:
            population_evaluator.close()
            if ray is not None:
                ray.shutdown()
    finally:
        if ray is not None:
            ray.cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    assert EnvError.__str__ is original_str
