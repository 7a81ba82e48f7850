"""Fault injection: what goes wrong in an env or an evaluation has a clear outcome, and nothing non-finite is learned."""

import signal
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import RETURN_TOLERANCE, assert_warned_at_caller, capture_logs, tiny_kwargs
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env

from sb3_xddpg import AEDDPG, XDDPG, XTD3, SplitReplayBuffer
from sb3_xddpg.common.evaluation import InProcessEvaluator, ProcessEvaluator


class Faulty(gym.Wrapper):
    """
    Pendulum with a fault injected at step ``at`` of the episodes whose reset seed is divisible by ``every`` (or of
    every ``every``-th episode when reset without a seed): a non-finite reward or observation.
    """

    def __init__(self, env: gym.Env, fault: str, at: int = 5, every: int = 3) -> None:
        super().__init__(env)
        self.fault, self.at, self.every = fault, at, every
        self.episodes, self.t, self.faulty = 0, 0, False

    def reset(self, *, seed=None, options=None):
        self.episodes += 1
        self.t = 0
        self.faulty = (seed % self.every == 0) if seed is not None else (self.episodes % self.every == 0)
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.t += 1
        if self.faulty and self.t == self.at:
            if self.fault == "nan_reward":
                reward = float("nan")
            elif self.fault == "-inf_reward":
                reward = -float("inf")
            elif self.fault == "nan_obs":
                obs = np.full_like(obs, np.nan)
        return obs, reward, terminated, truncated, info


def faulty_pendulum(fault: str):
    return lambda: Faulty(gym.make("Pendulum-v1"), fault)


def assert_finite_model(model) -> None:
    for name, params in (("actor", model.actor.parameters()), ("critic", model.critic.parameters())):
        assert all(th.isfinite(p).all() for p in params), f"{name} has non-finite parameters"
    buffer = model.replay_buffer
    memories = [(buffer, buffer.size()), (buffer.genetic, None), (buffer.episodic, None)]
    for memory, size in memories:
        if memory is None:
            continue
        n = memory.size() if size is None else size
        for field in ("observations", "next_observations", "actions", "rewards"):
            assert np.isfinite(getattr(memory, field)[:n]).all(), field


def save_load_train(model, tmp_path) -> None:
    model.save(tmp_path / "model")
    model.save_replay_buffer(tmp_path / "buffer")
    loaded = type(model).load(tmp_path / "model", env=model.env)
    loaded.load_replay_buffer(tmp_path / "buffer")
    assert loaded.replay_buffer.memory_sizes() == model.replay_buffer.memory_sizes()
    if hasattr(model, "population"):
        assert th.equal(loaded.population, model.population)
    loaded.learn(400, reset_num_timesteps=False)
    assert_finite_model(loaded)


@pytest.mark.slow
@pytest.mark.parametrize("fault", ["nan_reward", "-inf_reward", "nan_obs"])
def test_non_finite_population_transitions_never_enter_a_memory(fault, tmp_path):
    model = XDDPG("MlpPolicy", "Pendulum-v1", population_env=faulty_pendulum(fault), **tiny_kwargs(XDDPG, n_eval_episodes=3))
    with pytest.warns(RuntimeWarning, match="VecCheckNan"):
        model.learn(3_000)
    dropped = model.replay_buffer.n_non_finite["genetic"]
    assert dropped > 0
    assert model.replay_buffer.memory_sizes()["genetic"] == model.eval_timesteps - dropped
    assert model.logger.name_to_value.get("memory/non_finite_dropped", dropped) == dropped
    assert_finite_model(model)
    save_load_train(model, tmp_path)


class Diverge(BaseCallback):
    """Makes the learner's actor NaN once ``num_timesteps`` reaches ``at``, as a training that diverged leaves it."""

    def __init__(self, at: int) -> None:
        super().__init__()
        self.at, self.diverged_at = at, None

    def _on_step(self) -> bool:
        if self.diverged_at is None and self.num_timesteps >= self.at:
            self.diverged_at = self.num_timesteps
            with th.no_grad():
                for parameter in self.model.actor.parameters():
                    parameter.fill_(float("nan"))
        return True


@pytest.mark.slow
@pytest.mark.parametrize(
    "model_class, asynchronous",
    [(XDDPG, False), (XTD3, False), (XDDPG, True)],
    ids=["XDDPG", "XTD3", "XDDPG-async"],
)
def test_a_learner_whose_training_diverged_crosses_no_bridge_and_is_named(model_class, asynchronous):
    evaluation = dict(async_generations=True, evaluator="processes", n_eval_workers=2) if asynchronous else {}
    kwargs = tiny_kwargs(model_class, guided_fraction=0.5, guided_steps=2, **evaluation)
    model = model_class("MlpPolicy", "Pendulum-v1", **kwargs)
    rows = capture_logs(model)
    diverge = Diverge(at=3_000)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        model.learn(8_000, callback=diverge)
    assert diverge.diverged_at is not None
    assert_warned_at_caller(record, r"The learner's actor.* hold NaN or infinite parameters: its training diverged")
    assert_warned_at_caller(record, r"explorer memory.*so the learner.s actor gave them")
    assert not [w for w in record if "Guided offspring" in str(w.message)]  # no guided steps on a NaN critic
    # Nothing the diverged learner did reached the population: no NaN actor was evaluated, so none of the
    # population's transitions was dropped, and every generation after it ran without it.
    assert model.replay_buffer.n_non_finite["genetic"] == 0
    flags = [row["ga/learner_non_finite"] for row in rows if "ga/learner_non_finite" in row]
    assert 0 < flags.index(1) and set(flags[flags.index(1) :]) == {1}, flags  # finite, then diverged for good
    assert model.last_generation.injected_index is None
    assert all(th.isfinite(p).all() for p in model.champion.parameters())
    with th.no_grad():
        assert th.isfinite(model.champion(th.zeros(1, 3))).all()


@pytest.mark.parametrize("model_class", [XDDPG, XTD3])
def test_a_diverged_learner_is_not_deployed_when_no_champion_was_crowned(model_class):
    # No generation fits 1,000 steps, so model.champion would be the learner's actor: here a NaN one.
    model = model_class("MlpPolicy", "Pendulum-v1", **tiny_kwargs(model_class, generation_freq=5_000))
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        model.learn(1_000, callback=Diverge(at=100))
    assert model.generation == 0 and not model.champion_state.crowned
    assert_warned_at_caller(
        record, r"crowned no champion: learn\(\) ran no generation.*model.champion raises until one is: the learner's actor"
    )
    with pytest.raises(ValueError, match=r"has no champion: learn\(\) ran no generation.*learner's actor.*NaN or infinite"):
        _ = model.champion


@pytest.mark.slow
@pytest.mark.parametrize("model_class", [AEDDPG, XDDPG])
def test_non_finite_explorer_transitions_never_enter_a_memory(model_class, tmp_path):
    env = make_vec_env(lambda: Faulty(gym.make("Pendulum-v1"), "nan_obs", at=20, every=2), n_envs=2, seed=0)
    kwargs = tiny_kwargs(model_class, explorer_noise_scales=[0.5, 2.0])
    if model_class is XDDPG:
        kwargs["population_env"] = "Pendulum-v1"
    model = model_class("MlpPolicy", env, **kwargs)
    with pytest.warns(RuntimeWarning, match="explorer memory"):
        model.learn(3_000)
    assert model.replay_buffer.n_non_finite["explorer"] > 0
    assert_finite_model(model)
    # Episodes with a non-finite step are kept out of the episodic memory; the others still enter it.
    assert model.replay_buffer.memory_sizes()["episodic"] > 0
    save_load_train(model, tmp_path)


def test_episodic_memory_keeps_working_after_a_non_finite_episode():
    space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    buffer = SplitReplayBuffer(1_000, space, space, "cpu", genetic_buffer_size=0, genetic_fraction=0.0,
                               episodic_buffer_size=500, episodic_fraction=0.5, episodic_return_quantile=0.5)  # fmt: skip

    def episode(rewards):
        for t, reward in enumerate(rewards):
            done = np.array([t == len(rewards) - 1])
            buffer.add(np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)), np.array([reward]), done, [{}])

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        episode([1.0, float("nan"), 1.0])  # spoiled: neither stored nor counted in the quantile's window
    assert buffer.episodic.size() == 0 and len(buffer.recent_episode_returns) == 0
    episode([1.0, 1.0])  # the first complete episode is kept
    episode([0.0, 0.0])  # below the median: dropped
    episode([2.0, 2.0])  # above: kept (with a NaN in the window, no episode would ever pass again)
    assert buffer.episodic.size() == 4
    assert list(buffer.recent_episode_returns) == [2.0, 0.0, 4.0]


class Interrupted(Exception):
    pass


@pytest.mark.slow
def test_interrupted_process_evaluation_does_not_feed_a_later_one():
    from stable_baselines3 import DDPG

    actor = DDPG("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(net_arch=[64, 64]), seed=0).policy.make_actor()
    n_params = sum(p.numel() for p in actor.parameters())
    generator = th.Generator().manual_seed(0)
    population_a, population_b = (0.3 * th.randn(4, n_params, generator=generator) for _ in range(2))
    # 480,000 steps in waves of at most 128 envs per worker: seconds even on a quiet machine, so the 0.3 s alarm
    # always lands inside it (60 episodes per individual finished in under 0.3 s once the machine was idle).
    long_seeds, seeds_b = np.arange(4 * 600).reshape(4, 600), np.arange(10_000, 10_008).reshape(4, 2)
    env_fn = lambda: gym.make("Pendulum-v1")  # noqa: E731
    evaluator = ProcessEvaluator(env_fn, actor, n_workers=2)

    def interrupt(signum, frame):
        raise Interrupted

    previous = signal.signal(signal.SIGALRM, interrupt)
    try:
        evaluator.evaluate(population_a, seeds_b)  # the workers are up
        signal.setitimer(signal.ITIMER_REAL, 0.3)
        with pytest.raises(Interrupted):
            evaluator.evaluate(population_a, long_seeds)  # interrupted mid-way
        signal.setitimer(signal.ITIMER_REAL, 0)
        rollout = evaluator.evaluate(population_b, seeds_b)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
        evaluator.close()
    expected = InProcessEvaluator(env_fn, actor).evaluate(population_b, seeds_b, collect_transitions=False)
    np.testing.assert_allclose(rollout.fitness, expected.fitness, **RETURN_TOLERANCE)


class CounterEnv(gym.Env):
    """Observation = steps since reset: a valid transition has next_obs = obs + 1."""

    observation_space = gym.spaces.Box(0.0, 1e6, (1,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    resets = 0
    fail_at_reset: int | None = None

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        type(self).resets += 1
        if type(self).resets == type(self).fail_at_reset:
            raise RuntimeError("injected failure")
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        return np.full(1, self.t, np.float32), 0.0, False, self.t >= 50, {}


def test_failed_generation_neither_loses_the_chain_of_transitions_nor_stores_a_wrong_one(tmp_path):
    class PopulationCounter(CounterEnv):
        resets, fail_at_reset = 0, 9  # a reset of the second generation raises, once

    model = XDDPG("MlpPolicy", CounterEnv(), population_env=PopulationCounter, **tiny_kwargs(XDDPG, generation_freq=60))
    with pytest.raises(Exception, match="injected failure"):
        model.learn(2_000)
    assert model.generation == 1
    # The generation runs after SB3 stored the explorer step that made it due: no explorer transition is lost.
    assert model.replay_buffer.size() == model.explorer_timesteps
    model.learn(1_000, reset_num_timesteps=False)
    assert model.generation >= 2
    buffer = model.replay_buffer
    n = buffer.size()
    steps = buffer.next_observations[:n, 0, 0] - buffer.observations[:n, 0, 0]
    assert (steps == 1).all(), f"transitions spanning {set(steps.tolist()) - {1.0}} env steps"
    save_load_train(model, tmp_path)


def test_load_checks_what_the_constructor_checks(tmp_path):
    from sb3_xddpg import GA

    model = XDDPG("MlpPolicy", "Pendulum-v1", **tiny_kwargs(XDDPG))
    model.save(tmp_path / "model")
    with pytest.raises(ValueError, match="async_generations=True needs an evaluator with workers"):
        XDDPG.load(tmp_path / "model", custom_objects=dict(async_generations=True, evaluator="in_process"))
    with pytest.raises(ValueError, match="mutation_sigma"):
        XDDPG.load(tmp_path / "model", custom_objects=dict(mutation_sigma=float("inf")))
    # A population of another size in the file: named at load, not an IndexError in learn.
    with pytest.raises(ValueError, match="saved population has shape"):
        XDDPG.load(tmp_path / "model", custom_objects=dict(population_size=6))
    ga = GA("MlpPolicy", "Pendulum-v1", **tiny_kwargs(GA))
    ga.save(tmp_path / "ga")
    with pytest.raises(ValueError, match="population_size"):
        GA.load(tmp_path / "ga", custom_objects=dict(population_size="4"))


@pytest.mark.parametrize("population_env", ["MountainCarContinuous-v0", lambda: gym.make("LunarLanderContinuous-v3")])
def test_population_env_with_other_spaces_is_refused_at_construction(population_env):
    with pytest.raises(ValueError, match=r"(?s)observation space .* but the model's observation space"):
        XDDPG("MlpPolicy", "Pendulum-v1", population_env=population_env, **tiny_kwargs(XDDPG))


def test_replay_buffer_with_other_memory_settings_is_refused(tmp_path):
    model = XDDPG("MlpPolicy", "Pendulum-v1", **tiny_kwargs(XDDPG))
    model.learn(500)
    model.save_replay_buffer(tmp_path / "buffer")
    plain = XDDPG("MlpPolicy", "Pendulum-v1", **tiny_kwargs(XDDPG, genetic_fraction=0.0, episodic_fraction=0.0))
    own = plain.replay_buffer
    with pytest.raises(ValueError, match="memory settings"):
        plain.load_replay_buffer(tmp_path / "buffer")
    assert plain.replay_buffer is own and plain.replay_buffer.genetic_fraction == 0.0  # kept, not replaced
    twin = XDDPG("MlpPolicy", "Pendulum-v1", **tiny_kwargs(XDDPG))
    twin.load_replay_buffer(tmp_path / "buffer")
    assert twin.replay_buffer.memory_sizes() == model.replay_buffer.memory_sizes()


class Hang(gym.Wrapper):
    """Pendulum whose episodes reset with seed 7 hang at their third step."""

    def reset(self, *, seed=None, options=None):
        self.hang, self.t = seed == 7, 0
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        self.t += 1
        if self.hang and self.t == 3:
            import time

            time.sleep(3_600)
        return self.env.step(action)


@pytest.mark.slow
def test_hung_worker_times_out_named_and_is_replaced():
    from stable_baselines3 import DDPG

    from sb3_xddpg.common.evaluation import EvaluationWorkerError

    actor = DDPG("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(net_arch=[16]), seed=0).policy.make_actor()
    population = 0.1 * th.randn(4, sum(p.numel() for p in actor.parameters()), generator=th.Generator().manual_seed(0))
    env_fn = lambda: Hang(gym.make("Pendulum-v1"))  # noqa: E731
    evaluator = ProcessEvaluator(env_fn, actor, n_workers=2, timeout=5.0)
    try:
        with pytest.raises(EvaluationWorkerError, match=r"worker 1 \(pid \d+\) timed out while evaluating individuals 2-3"):
            evaluator.evaluate(population, np.array([[1], [2], [7], [8]]))
        good = np.array([[1], [2], [3], [4]])
        rollout = evaluator.evaluate(population, good)  # a new pool
    finally:
        evaluator.close()
    expected = InProcessEvaluator(env_fn, actor).evaluate(population, good, collect_transitions=False)
    np.testing.assert_allclose(rollout.fitness, expected.fitness, **RETURN_TOLERANCE)


def test_loading_another_algorithms_file_names_the_algorithm_that_saved_it(tmp_path):
    from stable_baselines3 import DDPG

    from sb3_xddpg import GA

    XDDPG("MlpPolicy", "Pendulum-v1", **tiny_kwargs(XDDPG)).save(tmp_path / "xddpg")
    GA("MlpPolicy", "Pendulum-v1", **tiny_kwargs(GA)).save(tmp_path / "ga")
    DDPG("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(net_arch=[16])).save(tmp_path / "ddpg")
    with pytest.raises(ValueError, match=r"holds an XDDPG model .*, which GA cannot load: load it with XDDPG\.load"):
        GA.load(tmp_path / "xddpg")
    with pytest.raises(ValueError, match=r"holds a GA model .*, which XDDPG cannot load: load it with GA\.load"):
        XDDPG.load(tmp_path / "ga")
    with pytest.raises(
        ValueError,
        match=r"holds a model of another SB3 algorithm \(its policy is stable_baselines3\.td3\.policies\.TD3Policy\), "
        r"not one of XDDPG, XTD3, GA, AEDDPG, AETD3, so GA cannot load it: load it with the algorithm that saved it",
    ):
        GA.load(tmp_path / "ddpg")
    # The TD3 versions' files are told from the DDPG ones' by their learner's settings.
    from sb3_xddpg import AETD3, XTD3

    XTD3("MlpPolicy", "Pendulum-v1", **tiny_kwargs(XTD3)).save(tmp_path / "xtd3")
    AETD3("MlpPolicy", "Pendulum-v1", **tiny_kwargs(AETD3)).save(tmp_path / "aetd3")
    with pytest.raises(ValueError, match=r"holds an XTD3 model .*, which GA cannot load: load it with XTD3\.load"):
        GA.load(tmp_path / "xtd3")
    with pytest.raises(ValueError, match=r"holds an AETD3 model .*, which GA cannot load: load it with AETD3\.load"):
        GA.load(tmp_path / "aetd3")
    with pytest.raises(ValueError, match=r"holds a GA model .*, which XTD3 cannot load: load it with GA\.load"):
        XTD3.load(tmp_path / "ga")
    # A DDPG version loads its TD3 version's files and the other way round, as SB3's DDPG and TD3 do: the learner's
    # settings come from the file, and an error of another kind is raised as it is.
    assert XTD3.load(tmp_path / "xddpg").policy_delay == 1
    with pytest.raises(ValueError, match=r"^population_size must be an integer >= 2, got 1$"):
        XDDPG.load(tmp_path / "xtd3", custom_objects=dict(population_size=1))

    # Subclasses: the message names the class and what it is; a file of its own kind that fails for another reason
    # raises that error, not a claim that another algorithm saved it.
    class MyXDDPG(XDDPG):
        pass

    with pytest.raises(ValueError, match=r"holds a GA model .*, which MyXDDPG \(an XDDPG\) cannot load"):
        MyXDDPG.load(tmp_path / "ga")
    with pytest.raises(ValueError, match=r"^population_size must be an integer >= 2, got 1$"):
        MyXDDPG.load(tmp_path / "xddpg", custom_objects=dict(population_size=1))
    zoo = pytest.importorskip("sb3_xddpg.zoo")
    with pytest.raises(ValueError, match=r"^population_size must be an integer >= 2, got 1$"):
        zoo.ZooGA.load(tmp_path / "ga", custom_objects=dict(population_size=1))
    with pytest.raises(ValueError, match=r"holds an XDDPG model .*, which ZooGA \(a GA\) cannot load"):
        zoo.ZooGA.load(tmp_path / "xddpg")


@pytest.mark.parametrize(
    "saved, loading, message",
    [
        ("AEDDPG", "XDDPG", r"holds an AEDDPG model .*, which XDDPG cannot load: load it with AEDDPG\.load"),
        ("AETD3", "XTD3", r"holds an AETD3 model .*, which XTD3 cannot load: load it with AETD3\.load"),
        ("XDDPG", "AEDDPG", r"holds an XDDPG model .*, which AEDDPG cannot load: load it with XDDPG\.load"),
        ("XTD3", "AETD3", r"holds an XTD3 model .*, which AETD3 cannot load: load it with XTD3\.load"),
        ("DDPG", "XDDPG", r"holds a model of another SB3 algorithm .*, so XDDPG cannot load it"),
        ("TD3", "AETD3", r"holds a model of another SB3 algorithm .*, so AETD3 cannot load it"),
    ],
)
def test_a_file_that_sb3_would_load_with_defaults_for_what_it_lacks_is_refused(tmp_path, saved, loading, message):
    # SB3's load fills what the file lacks from the constructor: an XDDPG would get a random population and no
    # champion from an AEDDPG's file, an AEDDPG would carry an XDDPG's population settings as dead attributes.
    import stable_baselines3

    import sb3_xddpg

    saved_class = getattr(sb3_xddpg, saved, None) or getattr(stable_baselines3, saved)
    kwargs = (
        tiny_kwargs(saved_class) if saved_class.__module__.startswith("sb3_xddpg") else dict(policy_kwargs=dict(net_arch=[16]))
    )
    saved_class("MlpPolicy", "Pendulum-v1", **kwargs).save(tmp_path / "model")
    with pytest.raises(ValueError, match=message):
        getattr(sb3_xddpg, loading).load(tmp_path / "model")


class HugeRewards(gym.Env):
    """100-step episodes whose rewards are ``1e37 * (2 + action)``: finite in float32, returns of about 1e39-1e40
    that float32 cannot hold but float64 can."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(2, np.float32), {}

    def step(self, action):
        self.t += 1
        return np.zeros(2, np.float32), 1e37 * (2.0 + float(action[0])), False, self.t >= 100, {}


def test_huge_but_finite_returns_are_ranked_and_counted_as_valid():
    from stable_baselines3.common.logger import Logger

    from sb3_xddpg import GA

    model = GA("MlpPolicy", HugeRewards(), population_env=HugeRewards, **tiny_kwargs(GA))
    records = {}

    class Recording(Logger):
        def record(self, key, value, exclude=None):
            records[key] = value

    model.set_logger(Recording(None, []))
    model.learn(1_500)
    assert records["ga/n_invalid_fitness"] == 0
    assert model.champion_generation >= 0, "finite returns beyond float32 were ranked as invalid"
    result = model.run_generation()
    assert np.isfinite(result.fitness).all() and result.fitness.max() > np.finfo(np.float32).max
    assert int(result.elites[0]) == int(np.argmax(result.fitness)), "selection is blind to returns beyond float32"
    assert np.isfinite(float(model.champion_fitness)) and float(model.champion_fitness) > 1e39
