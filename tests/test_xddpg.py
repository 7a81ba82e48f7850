import itertools

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import capture_logs, tiny_kwargs
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, EvalCallback, StopTrainingOnRewardThreshold
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import SubprocVecEnv, VecNormalize

from sb3_xddpg import AEDDPG, GA, XDDPG
from sb3_xddpg.common.noise import ExplorerActionNoise
from sb3_xddpg.common.population import actor_to_vector, vector_to_actor


def spy_generations(model):
    """Record, for every generation, the DDPG actor's parameters at its start and its result."""
    calls = []
    run_generation = model.run_generation

    def spy(injected=None, **kwargs):
        actor_before = actor_to_vector(model.actor)
        result = run_generation(injected, **kwargs)
        calls.append((actor_before, result))
        return result

    model.run_generation = spy
    return calls


def test_injected_individual_is_the_current_ddpg_actor():
    model = XDDPG("MlpPolicy", "Pendulum-v1", **tiny_kwargs(XDDPG, generation_freq=300))
    calls = spy_generations(model)
    model.learn(4_000)
    assert len(calls) >= 2
    for actor_before, result in calls:
        assert result.injected_index == model.population_size - 1
        assert th.equal(result.population[result.injected_index], actor_before)
    # The actor learned between generations, so the check above is not comparing a constant.
    assert not th.equal(calls[0][0], calls[1][0])


@pytest.mark.slow
def test_elites_survive_into_the_next_generation_unchanged():
    model = XDDPG("MlpPolicy", "Pendulum-v1", **tiny_kwargs(XDDPG, generation_freq=300, elite_fraction=0.5))
    calls = spy_generations(model)
    model.learn(4_000)
    (_, first), (_, second) = calls[0], calls[1]
    assert len(first.elites) == 2
    # The next generation starts with the elites, best first; the injection only replaces the last row.
    assert th.equal(second.population[:2], first.population[first.elites])
    assert np.allclose(first.fitness[first.elites.numpy()], np.sort(first.fitness)[::-1][:2])


@pytest.mark.slow
def test_transitions_go_to_their_memories_and_timesteps_add_up():
    model = XDDPG("MlpPolicy", "Pendulum-v1", **tiny_kwargs(XDDPG, generation_freq=300))
    calls = spy_generations(model)
    model.learn(4_000)
    sizes = model.replay_buffer.memory_sizes()
    challenge = model.final_challenge.held_out  # the deployed-policy rule's episodes come after the generations
    eval_steps = sum(result.n_steps for _, result in calls) + sum(r.n_steps for r in challenge)
    assert sum(len(result.held_out) for _, result in calls) > 0 and challenge
    assert model.eval_timesteps == eval_steps == sizes["genetic"]
    assert model.explorer_timesteps == sizes["explorer"]
    assert model.num_timesteps == model.explorer_timesteps + model.eval_timesteps
    assert model.num_timesteps == 4_000  # generations never pass the budget; one explorer fills it exactly
    # The genetic memory holds exactly the evaluation transitions, in order.
    stored = model.replay_buffer.genetic.observations[:eval_steps, 0]
    evaluated = [result.transitions().observations for _, result in calls] + [r.transitions.observations for r in challenge]
    np.testing.assert_array_equal(stored, np.concatenate(evaluated))


@pytest.mark.slow
def test_learn_counts_every_env_step_with_several_explorers():
    env = make_vec_env("Pendulum-v1", n_envs=3, seed=0)
    model = XDDPG("MlpPolicy", env, **tiny_kwargs(XDDPG, generation_freq=600))
    model.learn(3_000)
    assert model.num_timesteps == model.explorer_timesteps + model.eval_timesteps
    assert model.explorer_timesteps % 3 == 0 and model.eval_timesteps % 200 == 0
    assert model.generation >= 1
    assert isinstance(model.action_noise, ExplorerActionNoise) and len(model.action_noise.noises) == 3
    scales = model.action_noise.scales
    assert scales[0] < scales[1] < scales[2]


class CountingCallback(BaseCallback):
    def __init__(self, stop_at=None):
        super().__init__()
        self.stop_at = stop_at

    def _on_step(self):
        return self.stop_at is None or self.n_calls < self.stop_at


@pytest.mark.slow
@pytest.mark.parametrize("model_class", [XDDPG, AEDDPG])
def test_callbacks_see_every_explorer_step_and_can_stop(model_class):
    model = model_class("MlpPolicy", "Pendulum-v1", **tiny_kwargs(model_class))
    counter = CountingCallback()
    model.learn(1_500, callback=counter)
    explorer_steps = model.explorer_timesteps if model_class is XDDPG else model.num_timesteps
    assert counter.n_calls == explorer_steps

    stopper = CountingCallback(stop_at=120)
    model.learn(10_000, callback=[stopper])
    assert stopper.n_calls == 120
    assert model.num_timesteps < 10_000


def test_ga_callbacks_run_once_per_generation():
    model = GA("MlpPolicy", "Pendulum-v1", **tiny_kwargs(GA, champion_eval_episodes=0))  # no held-out episodes
    counter = CountingCallback()
    model.learn(3_000, callback=counter)
    # 800 steps per generation: three whole ones, then a fourth truncated to the 600 steps left (4 episodes of 150).
    assert counter.n_calls == model.generation == 4
    assert model.num_timesteps == model.eval_timesteps == 3_000
    assert model.last_generation.cut_by_budget
    stopper = CountingCallback(stop_at=2)
    model.learn(10_000, callback=stopper)
    assert model.generation == 4 + 2  # the generation counter belongs to the population: it never resets


def test_sb3_callbacks_work(tmp_path):
    model = XDDPG("MlpPolicy", "Pendulum-v1", **tiny_kwargs(XDDPG))
    eval_env = make_vec_env("Pendulum-v1", n_envs=1, seed=1)
    stop = StopTrainingOnRewardThreshold(reward_threshold=-1e9)  # any return beats it: stop at the first evaluation
    evaluation = EvalCallback(eval_env, callback_on_new_best=stop, eval_freq=400, n_eval_episodes=1, log_path=str(tmp_path))
    checkpoint = CheckpointCallback(save_freq=200, save_path=str(tmp_path / "ckpt"), name_prefix="xddpg")
    model.learn(5_000, callback=[checkpoint, evaluation])
    assert evaluation.n_calls == 400
    assert (tmp_path / "evaluations.npz").exists()
    # One checkpoint every 200 explorer steps, named after num_timesteps (which includes evaluation steps).
    saved = sorted((tmp_path / "ckpt").iterdir(), key=lambda p: int(p.name.split("_")[1]))
    assert [p.name.startswith("xddpg_") for p in saved] == [True, True]
    assert XDDPG.load(saved[-1]).num_timesteps == model.num_timesteps
    assert model.final_challenge is None  # a learn a callback stopped plays no deployed-policy challenge


def test_same_seed_same_run():
    runs = []
    for _ in range(2):
        model = XDDPG("MlpPolicy", "Pendulum-v1", **tiny_kwargs(XDDPG, seed=3))
        model.learn(2_000)
        runs.append(model)
    a, b = runs
    assert th.equal(a.population, b.population)
    assert th.equal(actor_to_vector(a.actor), actor_to_vector(b.actor))
    assert a.num_timesteps == b.num_timesteps and float(a.champion_fitness) == float(b.champion_fitness)


@pytest.mark.slow
def test_subproc_explorers():
    env = make_vec_env("Pendulum-v1", n_envs=2, seed=0, vec_env_cls=SubprocVecEnv)
    try:
        model = XDDPG("MlpPolicy", env, **tiny_kwargs(XDDPG, generation_freq=400))
        model.learn(3_000)
        assert model.generation >= 1
        assert model.num_timesteps == model.explorer_timesteps + model.eval_timesteps
    finally:
        env.close()


@pytest.mark.slow
def test_population_sees_observations_normalized_like_the_learner():
    env = VecNormalize(make_vec_env("Pendulum-v1", n_envs=1, seed=0), norm_reward=False)
    model = XDDPG("MlpPolicy", env, **tiny_kwargs(XDDPG, generation_freq=500))
    calls = spy_generations(model)
    evaluator = model.population_evaluator
    evaluate = evaluator.evaluate
    learner_stats = []

    def spy(population, seeds, *args, **kwargs):
        if seeds.max() < 2**31:  # a generation's evaluation (held-out episodes have seeds of their own)
            learner_stats.append((env.obs_rms.mean.copy(), env.obs_rms.var.copy()))
        return evaluate(population, seeds, *args, **kwargs)

    evaluator.evaluate = spy
    model.learn(3_000)  # a generation at 500 explorer steps (1,200 steps), and 1,000 kept for the final challenge
    _, result = calls[-1]
    mean, var = learner_stats[-1]
    transitions = result.rollout.transitions
    injected = transitions.individuals == result.injected_index
    raw = transitions.observations[injected]
    # The genetic memory stores raw observations (as SB3 stores the explorers' ones)...
    assert np.abs(raw[:, 2]).max() > 1.5  # angular velocity, unnormalized
    # ...and the actions are the injected actor's response to observations normalized with the learner's
    # statistics at the time of the generation.
    actor = model.individual(result.population[result.injected_index])
    with th.no_grad():
        normalized = np.clip((raw - mean) / np.sqrt(var + env.epsilon), -env.clip_obs, env.clip_obs)
        on_normalized = actor(th.as_tensor(normalized, dtype=th.float32)).numpy()
        on_raw = actor(th.as_tensor(raw)).numpy()
    np.testing.assert_allclose(transitions.actions[injected], on_normalized, atol=1e-5)
    assert np.abs(transitions.actions[injected] - on_raw).max() > 0.05


@pytest.mark.slow
def test_champion_is_a_usable_sb3_policy(tmp_path):
    from stable_baselines3.td3.policies import Actor

    model = XDDPG("MlpPolicy", "Pendulum-v1", **tiny_kwargs(XDDPG))
    with pytest.raises(ValueError, match=r"XDDPG has no champion: learn\(\) has not been called yet"):
        _ = model.champion
    model.learn(1_500)
    champion = model.champion
    assert th.equal(actor_to_vector(champion), model.champion_params)
    mean_return, _ = evaluate_policy(champion, gym.make("Pendulum-v1"), n_eval_episodes=2)
    assert np.isfinite(mean_return)
    champion.save(tmp_path / "champion.pth")
    restored = Actor.load(tmp_path / "champion.pth")
    obs = np.zeros(3, np.float32)
    assert np.allclose(restored.predict(obs, deterministic=True)[0], champion.predict(obs, deterministic=True)[0])
    # model.predict keeps SB3's meaning: the DDPG actor.
    assert np.allclose(model.predict(obs, deterministic=True)[0], model.actor.predict(obs, deterministic=True)[0])


def test_ga_predicts_with_its_champion():
    model = GA("MlpPolicy", "Pendulum-v1", **tiny_kwargs(GA))
    model.learn(1_600)
    assert model.champion_generation >= 0
    assert th.equal(actor_to_vector(model.policy.actor), model.champion_params)
    obs = np.ones(3, np.float32)
    assert np.allclose(model.predict(obs)[0], model.champion.predict(obs)[0])


def test_nan_returns_do_not_poison_selection():
    class NaNReward(gym.Wrapper):
        def step(self, action):
            obs, reward, terminated, truncated, info = super().step(action)
            return obs, (float("nan") if action[0] > 0 else reward), terminated, truncated, info

    model = GA("MlpPolicy", "Pendulum-v1", population_env=lambda: NaNReward(gym.make("Pendulum-v1")), **tiny_kwargs(GA))
    model.learn(2_000)
    result = model.last_generation
    assert np.isfinite(float(model.champion_fitness)) or np.isnan(result.fitness).all()
    invalid = np.isnan(result.fitness)
    if invalid.any() and not invalid.all():
        assert not np.isin(result.elites.numpy(), np.flatnonzero(invalid)).any() or result.elites.numel() > (~invalid).sum()


@pytest.mark.slow
def test_tensorboard_log(tmp_path):
    model = XDDPG("MlpPolicy", "Pendulum-v1", tensorboard_log=str(tmp_path), **tiny_kwargs(XDDPG))
    model.learn(1_500)
    runs = list(tmp_path.iterdir())
    assert len(runs) == 1 and runs[0].name.startswith("XDDPG")
    assert any(f.name.startswith("events.out") for f in runs[0].iterdir())


def test_logged_generation_keys():
    model = XDDPG("MlpPolicy", "Pendulum-v1", **tiny_kwargs(XDDPG))
    rows = capture_logs(model)
    model.learn(2_600)  # a generation (1,200 steps) after 200, with 1,000 kept for the final challenge
    logged = {key: value for row in rows for key, value in row.items()}
    for key in [
        "ga/generation",
        "ga/best_fitness",
        "ga/mean_fitness",
        "ga/std_fitness",
        "ga/champion_fitness",
        "ga/injected_fitness",
        "ga/injected_rank",
        "ga/injected_survived",
        "ga/eval_time_s",
        "ga/eval_timesteps",
        "ga/explorer_timesteps",
        "memory/genetic_size",
        "memory/explorer_size",
        "memory/episodic_size",
    ]:
        assert key in logged, key
    assert 1 <= logged["ga/injected_rank"] <= 4


def test_individual_loads_a_population_row():
    model = XDDPG("MlpPolicy", "Pendulum-v1", **tiny_kwargs(XDDPG))
    actor = model.individual(model.population[2])
    assert th.equal(actor_to_vector(actor), model.population[2])
    vector_to_actor(model.population[1], actor)
    assert th.equal(actor_to_vector(actor), model.population[1])


def updates_per_step(model, budget):
    model.learn(budget)
    return model._n_updates / (model.num_timesteps - model.learning_starts)


@pytest.mark.slow
@pytest.mark.parametrize("n_envs", [1, 3])
def test_updates_per_env_step_match_ddpg(n_envs):
    from stable_baselines3 import DDPG

    settings = dict(policy_kwargs=dict(net_arch=[16, 16]), seed=0, learning_starts=300, buffer_size=5_000, batch_size=32)
    ddpg = updates_per_step(DDPG("MlpPolicy", "Pendulum-v1", **settings), 3_000)
    assert ddpg == pytest.approx(1.0, abs=0.01)
    genetic = dict(population_size=4, n_eval_episodes=1, generation_freq=300, champion_eval_episodes=1)
    env = make_vec_env("Pendulum-v1", n_envs=n_envs, seed=0)
    erl = XDDPG("MlpPolicy", env, genetic_updates_per_step=1.0, **settings, **genetic)
    assert updates_per_step(erl, 3_000) == pytest.approx(ddpg, rel=0.1)
    assert erl.genetic_updates > 0 and erl._n_updates - erl.genetic_updates > 0
    # The default (0): one update per explorer transition, none for the generations', whatever n_envs is.
    env = make_vec_env("Pendulum-v1", n_envs=n_envs, seed=0)
    default = XDDPG("MlpPolicy", env, **settings, **genetic)
    default.learn(3_000)
    assert default.genetic_updates == 0
    # Explorer transitions collected before num_timesteps (evaluation steps included) passed learning_starts earn none.
    assert default.explorer_timesteps - default.learning_starts - n_envs <= default._n_updates <= default.explorer_timesteps
    assert default.logger.name_to_value["train/genetic_updates"] == 0
    # AE-DDPG's default keeps DDPG's one update per transition with several explorers too.
    aeddpg = AEDDPG("MlpPolicy", make_vec_env("Pendulum-v1", n_envs=n_envs, seed=0), **settings)
    assert updates_per_step(aeddpg, 3_000) == pytest.approx(ddpg, rel=0.01)


def test_genetic_updates_per_step_is_validated():
    for bad in (-0.5, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="genetic_updates_per_step"):
            XDDPG("MlpPolicy", "Pendulum-v1", genetic_updates_per_step=bad)


def test_the_generation_interval_follows_the_learner_within_its_bounds(tmp_path):
    from types import SimpleNamespace

    model = XDDPG("MlpPolicy", "Pendulum-v1", **tiny_kwargs(XDDPG, generation_freq_bounds=(100, 800)))
    intervals = []
    for rank in (1, 1, 1, 1, 2, 4, 4, 4):  # n_elites is round(0.2 * 4) = 1: only rank 1 is a win
        model._follow_the_learner(SimpleNamespace(injected_rank=rank, cut_by_budget=False))
        intervals.append(model.generation_interval)
    assert intervals == [400, 800, 800, 800, 400, 200, 100, 100]
    model._follow_the_learner(SimpleNamespace(injected_rank=1, cut_by_budget=True))  # a cut generation says nothing
    assert model.generation_interval == 100
    # In learn: each generation comes generation_interval explorer steps after the previous one, and the interval
    # is saved.
    model.generation_interval = 400
    seen = []  # (explorer steps at a generation, the interval it leaves)
    store = model._learn_from_generation
    model._learn_from_generation = lambda result: (
        store(result),
        seen.append((model.explorer_timesteps, model.generation_interval)),
    )
    model.learn(4_000)
    assert len(seen) >= 2 and seen[0][0] == 400
    for (before, interval), (after, _) in itertools.pairwise(seen):
        assert after - before == interval and 100 <= interval <= 800
    model.save(tmp_path / "model")
    assert XDDPG.load(tmp_path / "model").generation_interval == model.generation_interval
    fixed = XDDPG("MlpPolicy", "Pendulum-v1", **tiny_kwargs(XDDPG))
    fixed._follow_the_learner(SimpleNamespace(injected_rank=1, cut_by_budget=False))
    assert fixed.generation_interval == fixed.generation_freq == 200
