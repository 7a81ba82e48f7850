"""
X-DDPG's ``fitness_horizon`` (ERL-Re2's cheaper fitness): once the critic trains, a generation's evaluation episodes
stop after H steps and each cut one is worth its H rewards plus ``gamma ** H * Q1(s_H, pi_i(s_H))``; the held-out
episodes stay whole, every step taken is counted, and the cut is stored as a truncation.
"""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import capture_logs, tiny_kwargs
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from sb3_xddpg import XDDPG, XTD3
from sb3_xddpg.common.loading import HYBRID_SETTINGS_BEFORE

HORIZON = 20
EPISODE = 50  # Pendulum's TimeLimit here: the held-out episodes' length
MODEL_CLASSES = [XDDPG, XTD3]


def pendulum():
    return gym.make("Pendulum-v1", max_episode_steps=EPISODE)


class EndsEarly(gym.Wrapper):
    """Pendulum whose episodes terminate after 5 to 34 steps, by reset seed (34 for a reset without one)."""

    def reset(self, *, seed=None, options=None):
        self.length, self.t = 5 + (29 if seed is None else seed) % 30, 0
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.t += 1
        return obs, reward, terminated or self.t >= self.length, truncated, info


def horizon_model(model_class, env=None, **overrides):
    kwargs = tiny_kwargs(model_class, evaluator="in_process", fitness_horizon=HORIZON)
    kwargs.update(overrides)
    return model_class("MlpPolicy", pendulum() if env is None else env, **kwargs)


def learn_recording(model, total_timesteps, replay_env=pendulum, **learn_kwargs):
    """
    :return: Every generation ``model`` runs during ``learn``, with the fitness :func:`replayed_fitness` expects (computed
        before the generation's gradient steps change the critic)
    """
    results, seeds, start, learn_from = [], [], model.search.start_generation, model._learn_from_generation

    def start_generation(injected=None):
        injected_index, drawn = start(injected)
        seeds.append(drawn)
        return injected_index, drawn

    def learn_from_generation(result):
        results.append((result, replayed_fitness(model, result, seeds[-1], replay_env)))
        learn_from(result)

    model.search.start_generation, model._learn_from_generation = start_generation, learn_from_generation
    model.learn(total_timesteps, **learn_kwargs)
    return results


def replayed_fitness(model, result, seeds, make):
    """
    :return: Each individual's fitness as the setting defines it, computed here: its episodes played again with
        ``predict``, each cut one's rewards plus ``gamma ** H`` times the critic's first Q of its last state and own action
    """
    vec_normalize = model.get_vec_normalize_env()
    normalize = (lambda obs: obs) if vec_normalize is None else vec_normalize.normalize_obs
    fitness = []
    for row, row_seeds in zip(result.population, seeds, strict=True):
        actor = model.individual(row)
        values = []
        for seed in row_seeds:
            env = make()
            obs, _ = env.reset(seed=int(seed))
            total, steps, ended = 0.0, 0, False
            while not ended and steps < HORIZON:
                action, _ = actor.predict(normalize(obs), deterministic=True)
                obs, reward, terminated, truncated, _ = env.step(action)
                total, steps, ended = total + float(reward), steps + 1, terminated or truncated
            if not ended:
                state = th.as_tensor(normalize(obs)[None], device=model.device)
                with th.no_grad():
                    q = model.critic.q1_forward(state, actor(state)).item()
                total += model.gamma**HORIZON * q
            values.append(total)
        fitness.append(np.mean(values))
    return np.array(fitness)


@pytest.fixture(scope="module", params=MODEL_CLASSES, ids=lambda cls: cls.__name__)
def trained(request):
    """A model trained with the horizon, every step of its population's envs counted, and what it logged."""
    counted = [0]

    class Counted(gym.Wrapper):
        def step(self, action):
            counted[0] += 1
            return self.env.step(action)

    model = horizon_model(request.param, population_env=lambda: Counted(pendulum()))
    rows = capture_logs(model)
    added, add = [], model.replay_buffer.add_genetic
    model.replay_buffer.add_genetic = lambda transitions: (added.append(transitions), add(transitions))
    results = learn_recording(model, 1_500)
    return dict(model=model, results=results, counted=counted[0], rows=rows, added=added)


def test_no_evaluation_episode_passes_the_horizon_and_every_step_taken_is_counted(trained):
    model, results = trained["model"], trained["results"]
    assert len(results) >= 2
    for result, _ in results:
        assert result.rollout.lengths.max() == HORIZON and result.rollout.n_horizon_cut == result.rollout.lengths.size
        assert not result.cut_by_budget  # a horizon cut is no budget cut: the generation selects
    # The steps counted are the steps taken: the population's envs', and the explorers'.
    assert trained["counted"] == model.budget.eval_timesteps
    assert model.num_timesteps == model.explorer_timesteps + model.budget.eval_timesteps
    logged = [row for row in trained["rows"] if "ga/fitness_horizon_cut" in row]
    assert [row["ga/fitness_horizon_cut"] for row in logged] == [r.rollout.lengths.size for r, _ in results]
    means = [row["ga/fitness_bootstrap_mean"] for row in logged]
    np.testing.assert_allclose(means, [r.rollout.bootstrap.mean() for r, _ in results])


def test_a_cut_episode_is_worth_its_rewards_and_the_discounted_critic_value(trained):
    for result, expected in trained["results"]:
        np.testing.assert_allclose(result.fitness, expected, rtol=1e-4)
        # The critic's part is not negligible: the plain returns of the H steps are not the fitness.
        assert not np.allclose(result.rollout.returns.mean(axis=1), expected, rtol=1e-3)
        np.testing.assert_allclose(result.rollout.values, result.rollout.returns + result.rollout.bootstrap)


@pytest.mark.slow
def test_the_critic_sees_the_cut_state_normalized_as_the_learner_does():
    env = VecNormalize(DummyVecEnv([pendulum]), norm_obs=True, norm_reward=False)
    model = horizon_model(XTD3, env, n_eval_episodes=2)  # two episodes per row: a row acts on both its states
    results = learn_recording(model, 1_500)
    assert results
    for result, expected in results:
        np.testing.assert_allclose(result.fitness, expected, rtol=1e-4)


def test_episodes_that_end_before_the_horizon_keep_their_plain_return():
    model = horizon_model(XTD3, EndsEarly(pendulum()), n_eval_episodes=3, generation_freq=100)
    results = learn_recording(model, 1_200, lambda: EndsEarly(pendulum()))
    rollouts = [result.rollout for result, _ in results]
    cut = np.concatenate([r.horizon_cut.ravel() for r in rollouts])
    assert cut.any() and not cut.all()  # both kinds of episodes
    for (result, expected), rollout in zip(results, rollouts, strict=True):
        ended = ~rollout.horizon_cut
        assert (rollout.lengths[ended] <= HORIZON).all() and (rollout.lengths[rollout.horizon_cut] == HORIZON).all()
        assert (rollout.bootstrap[ended] == 0).all() and (rollout.bootstrap[rollout.horizon_cut] != 0).all()
        np.testing.assert_array_equal(rollout.values[ended], rollout.returns[ended])
        np.testing.assert_allclose(result.fitness, expected, rtol=1e-4)
        # A terminated episode's last transition is a termination, not a timeout: the critic does not bootstrap there.
        transitions = rollout.transitions
        assert transitions.dones.sum() == rollout.lengths.size
        assert transitions.timeouts.sum() == rollout.n_horizon_cut


@pytest.mark.parametrize("model_class", MODEL_CLASSES)
def test_before_learning_starts_and_with_a_diverged_learner_fitness_is_whole_episodes(model_class):
    model = horizon_model(model_class, learning_starts=700)
    results = learn_recording(model, 2_000)
    whole = [r for r, _ in results if r.rollout.horizon_cut is None]
    cut = [r for r, _ in results if r.rollout.horizon_cut is not None]
    assert whole and cut, [r.rollout.lengths for r, _ in results]
    assert all((r.rollout.lengths == EPISODE).all() and r.rollout.bootstrap is None for r in whole)
    assert all((r.rollout.lengths == HORIZON).all() for r in cut)
    # A learner whose critic is not finite may not cross: no critic values the population either.
    with th.no_grad():
        next(model.critic.parameters()).fill_(float("nan"))
    with pytest.warns(RuntimeWarning, match="NaN or infinite"):
        after = learn_recording(model, 800, reset_num_timesteps=False)
    assert after and all(r.rollout.horizon_cut is None and (r.rollout.lengths == EPISODE).all() for r, _ in after)


def test_held_out_trials_and_the_final_challenge_play_whole_episodes(trained):
    model = trained["model"]
    assert all(result.rollout.n_horizon_cut for result, _ in trained["results"])  # while the evaluations are cut
    held_out = [r for result, _ in trained["results"] for r in result.held_out]
    assert held_out, "no held-out trial was played"
    final = model.budget.final_challenge
    assert final is not None and final.held_out
    for rollout in held_out + final.held_out:
        assert rollout.horizon_cut is None and (rollout.lengths == EPISODE).all()


def test_the_cut_is_stored_in_the_genetic_memory_as_a_truncation(trained):
    result = trained["results"][0][0]
    first = trained["added"][0]  # the first generation's transitions: its evaluation's, then its held-out ones
    n_eval = result.rollout.n_steps
    assert n_eval == result.rollout.lengths.size * HORIZON  # every episode cut after H steps
    # The lockstep emits step by step: the last row of each of the population's episodes is its step H - 1.
    last_step = np.zeros(len(first), dtype=bool)
    last_step[n_eval - result.rollout.lengths.size : n_eval] = True
    np.testing.assert_array_equal(first.dones[:n_eval], last_step[:n_eval])
    np.testing.assert_array_equal(first.timeouts[:n_eval], last_step[:n_eval])
    genetic = trained["model"].replay_buffer.genetic
    assert genetic.handle_timeout_termination  # SB3 then bootstraps at a timeout: dones * (1 - timeouts) is 0
    np.testing.assert_array_equal(genetic.dones[:n_eval, 0], first.dones[:n_eval])
    np.testing.assert_array_equal(genetic.timeouts[:n_eval, 0], first.timeouts[:n_eval])


@pytest.mark.parametrize("model_class", MODEL_CLASSES)
@pytest.mark.parametrize("bad", [0, -1, 1.5, True, 200_000, "20"])
def test_a_bad_fitness_horizon_is_refused_naming_it_and_its_range(model_class, bad):
    with pytest.raises(ValueError, match=r"fitness_horizon .*in \[1, 100000\]"):
        model_class("MlpPolicy", "Pendulum-v1", **tiny_kwargs(model_class, fitness_horizon=bad))


@pytest.mark.parametrize("model_class", MODEL_CLASSES)
def test_save_and_load_keep_fitness_horizon(model_class, tmp_path):
    model = horizon_model(model_class)
    model.save(tmp_path / "model.zip")
    loaded = model_class.load(tmp_path / "model.zip", env=pendulum(), evaluator="in_process")
    assert loaded.fitness_horizon == HORIZON
    loaded.learn(1_000)
    assert loaded.last_generation is not None and loaded.last_generation.rollout.lengths.max() == HORIZON
    assert model_class.load(tmp_path / "model.zip", fitness_horizon=None).fitness_horizon is None
    # Checked at load and at learn, as the constructor checks it.
    with pytest.raises(ValueError, match="fitness_horizon"):
        model_class.load(tmp_path / "model.zip", fitness_horizon=0)
    loaded.fitness_horizon = 1.5
    with pytest.raises(ValueError, match="fitness_horizon"):
        loaded.learn(10)


def test_a_file_saved_before_the_setting_trains_on_whole_episodes():
    from pathlib import Path

    assert "fitness_horizon" in HYBRID_SETTINGS_BEFORE and HYBRID_SETTINGS_BEFORE["fitness_horizon"] is None
    fixture = Path(__file__).parent / "data" / "xddpg_0.6.0.dev0.zip"
    assert XDDPG.load(fixture).fitness_horizon is None


@pytest.mark.slow
def test_asynchronous_generations_cut_and_value_their_episodes_too():
    model = horizon_model(XTD3, evaluator="processes", n_eval_workers=1, async_generations=True)
    results, store = [], model._learn_from_generation
    model._learn_from_generation = lambda result: (results.append(result), store(result))
    model.learn(1_500)
    assert results and model.num_timesteps == model.explorer_timesteps + model.budget.eval_timesteps
    for result in results:
        assert (result.rollout.lengths == HORIZON).all() and result.rollout.horizon_cut.all()
        assert result.rollout.bootstrap is not None and (result.rollout.bootstrap != 0).all()
