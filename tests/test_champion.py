"""The champion a user deploys is not an overestimate, and a generation never takes more than the budget left."""

import json
import warnings
import zipfile

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import assert_warned_at_caller, capture_logs, tiny_kwargs
from gymnasium import spaces
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_xddpg import GA, XDDPG, XTD3
from sb3_xddpg.common.population import actor_to_vector


class NoisyBandit(gym.Env):
    """One-step episodes: reward = action + N(0, 1). An individual's true mean is its (deterministic) action."""

    observation_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(1, np.float32), {}

    def step(self, action):
        return np.zeros(1, np.float32), float(action[0]) + self.np_random.normal(0.0, 1.0), True, False, {}


class RandomLengthEnv(gym.Env):
    """Episodes of 2 to 199 steps, drawn at reset: the cost of a generation varies from one to the next."""

    observation_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.length, self.t = int(self.np_random.integers(2, 200)), 0
        return np.zeros(2, np.float32), {}

    def step(self, action):
        self.t += 1
        return np.full(2, self.t / 100, np.float32), float(action[0]), False, self.t >= self.length, {}


def champion_gaps(champion_eval_episodes: int, n_seeds: int = 20) -> np.ndarray:
    """:return: champion_fitness minus the champion's true mean, for GA runs on the noisy bandit"""
    gaps = []
    for seed in range(n_seeds):
        model = GA(
            "MlpPolicy",
            NoisyBandit(),
            population_env=NoisyBandit,
            champion_eval_episodes=champion_eval_episodes,
            mutation_sigma=0.1,
            policy_kwargs=dict(net_arch=[8]),
            seed=seed,
            evaluator="in_process",
        )
        model.learn(3_000)
        true_mean = float(model.champion.predict(np.zeros(1, np.float32), deterministic=True)[0][0])
        gaps.append(float(model.champion_fitness) - true_mean)
    return np.asarray(gaps)


@pytest.mark.slow
def test_held_out_champion_is_unbiased_where_best_in_history_is_not():
    # Noise of std 1 per episode and 5-episode fitness: the best scalar fitness ever is the maximum of many means of
    # std 0.45, far above the true mean of the individual that got it (+1.04 +- 0.06 on these 20 seeds; with common
    # random numbers the individuals of a generation share their noise, so the maximum is over generations).
    best_in_history = champion_gaps(champion_eval_episodes=0)
    assert best_in_history.mean() > 0.5
    # A champion's own pooled held-out returns are biased too: champions whose pool is low by chance are dethroned
    # first, lucky ones stay (+0.106 +- 0.028 on these 300 seeds when champion_fitness was that pool's mean, without
    # common random numbers). champion_fitness rests on episodes that decide nothing, so it is unbiased (-0.011 +-
    # 0.029 on these seeds; +0.024 +- 0.030 without common random numbers).
    held_out = champion_gaps(champion_eval_episodes=3, n_seeds=300)
    standard_error = held_out.std() / np.sqrt(len(held_out))
    assert abs(held_out.mean()) < min(0.1, 3 * standard_error)


def test_champion_fitness_is_the_mean_of_its_held_out_returns_and_is_saved(tmp_path):
    model = XDDPG("MlpPolicy", "Pendulum-v1", **tiny_kwargs(XDDPG, champion_eval_episodes=2))
    model.learn(4_000)
    assert model.champion_generation >= 0
    assert len(model.champion_returns) >= 2 and len(model.champion_returns) % 2 == 0
    assert float(model.champion_fitness) == pytest.approx(float(model.champion_returns.mean()), rel=1e-6)
    # Every held-out step was counted and stored in the genetic memory.
    assert sum(r.n_steps for r in model.last_generation.held_out) > 0
    assert model.replay_buffer.memory_sizes()["genetic"] == model.eval_timesteps
    model.save(tmp_path / "model")
    loaded = XDDPG.load(tmp_path / "model")
    assert th.equal(loaded.champion_returns, model.champion_returns)
    assert th.equal(loaded.champion_trial_returns, model.champion_trial_returns)
    assert th.equal(loaded.champion_params, model.champion_params)
    # The champion is saved as one object, through SB3's dotted names, readable with weights_only=True.
    with zipfile.ZipFile(tmp_path / "model.zip") as archive, archive.open("pytorch_variables.pth") as file:
        variables = th.load(file, weights_only=True)
    assert th.equal(variables["champion_state.returns"], model.champion_state.returns)
    assert int(variables["champion_state._generation"]) == model.champion_state.generation == loaded.champion_generation
    assert "champion_state" not in json.loads(zipfile.ZipFile(tmp_path / "model.zip").read("data"))
    assert model.champion_state.held_out and loaded.champion_state.held_out


def test_a_champion_crowned_on_its_selection_returns_is_saved_as_such(tmp_path):
    model = GA("MlpPolicy", "Pendulum-v1", **tiny_kwargs(GA, champion_eval_episodes=0, common_random_numbers=False))
    model.learn(2_000)
    assert model.champion_state.crowned and not model.champion_state.held_out  # the best-in-history rule
    model.save(tmp_path / "model")
    assert not GA.load(tmp_path / "model").champion_state.held_out


def test_a_trial_reads_the_champions_rows_by_name_and_crowns_only_a_challenger_that_beats_its_pool():
    from sb3_xddpg.common.champion import Champion

    champion = Champion(th.zeros(3))
    assert not champion.crowned and champion.generation == -1 and float(champion.fitness) == -np.inf
    challengers = th.stack([th.full((3,), 1.0), th.full((3,), 2.0)])
    # Without a champion the trial rows are the challengers, and any finite mean wins (the best).
    assert th.equal(champion.trial_rows(challengers), challengers)
    assert champion.challenge(2, np.array([[1.0], [-5.0]]), np.array([1.0, -5.0])) == 0
    assert champion.challenge(2, np.array([[np.nan], [np.inf]]), np.array([np.nan, np.inf])) is None
    champion.crown(challengers[0], th.tensor([4.0, 6.0], dtype=th.float64), generation=3, held_out=True)
    assert champion.crowned and champion.generation == 3 and float(champion.fitness) == 5.0
    assert len(champion.trial_returns) == 0 and champion.params is not challengers[0]
    # With one, it plays twice after the challengers: its trial (pooled, the bar) and its estimate (its fitness).
    rows = champion.trial_rows(challengers)
    assert rows.shape == (4, 3) and th.equal(rows[2], champion.params) and th.equal(rows[3], champion.params)
    returns = np.array([[2.0], [3.0], [2.5], [0.0]])
    assert champion.challenge(2, returns, returns.mean(axis=1)) == 1  # 3.0 beats its trial pool of 2.5
    assert champion.trial_returns.tolist() == [2.5] and champion.returns.tolist() == [4.0, 6.0, 0.0]
    assert float(champion.fitness) == pytest.approx(10 / 3)
    returns = np.array([[2.0], [3.0], [3.5], [1.0]])
    assert champion.challenge(2, returns, returns.mean(axis=1)) is None  # its pool is now (2.5 + 3.5) / 2 = 3.0
    # The best-in-history rule: the fitter replaces it, the less fit does not.
    champion.crown_if_fitter(challengers[1], th.tensor([1.0], dtype=th.float64), th.tensor(1.0), generation=4)
    assert champion.generation == 3
    champion.crown_if_fitter(challengers[1], th.tensor([9.0], dtype=th.float64), th.tensor(9.0), generation=4)
    assert champion.generation == 4 and th.equal(champion.params, challengers[1])


def test_held_out_seeds_are_never_selection_seeds():
    model = GA("MlpPolicy", "Pendulum-v1", **tiny_kwargs(GA, champion_eval_episodes=1))
    seen = {"selection": [], "held_out": []}
    evaluate = model.population_evaluator.evaluate

    def spy(population, seeds, *args, **kwargs):
        kind = (
            "selection" if len(population) == model.population_size and seeds.shape[1] == model.n_eval_episodes else "held_out"
        )
        seen[kind].append(seeds.copy())
        return evaluate(population, seeds, *args, **kwargs)

    model.population_evaluator.evaluate = spy
    model.learn(6_000)
    selection, held_out = (
        np.concatenate([s.ravel() for s in seen["selection"]]),
        np.concatenate([s.ravel() for s in seen["held_out"]]),
    )
    assert len(held_out) > 0
    assert selection.max() < 2**31 <= held_out.min()


@pytest.mark.slow
@pytest.mark.parametrize("model_class", [GA, XDDPG])
def test_budget_is_never_exceeded_when_generations_grow(model_class):
    # Generation costs vary by a factor of several: the previous generation's cost is no bound for the next one.
    cut = 0
    for budget in (2_600, 3_100, 3_700, 4_400, 5_200, 6_100):  # each above the first generation's cost
        kwargs = tiny_kwargs(model_class, n_eval_episodes=3, generation_freq=150)
        kwargs.pop("generation_freq") if model_class is GA else None
        model = model_class("MlpPolicy", RandomLengthEnv(), population_env=RandomLengthEnv, **kwargs)
        results = []
        finish = model.finish_generation

        def spy(*args, _finish=finish, _results=results, **kw):
            _results.append(_finish(*args, **kw))
            return _results[-1]

        model.finish_generation = spy
        model.learn(budget)
        assert model.num_timesteps <= budget
        if model_class is XDDPG:
            assert model.num_timesteps == budget  # the explorers take whatever the generations leave
        cut += sum(r.cut_by_budget for r in results)
    assert cut > 0  # the rule was needed: some last generation had to be truncated


def test_a_generation_cut_by_the_budget_changes_neither_population_nor_champion():
    model = GA("MlpPolicy", RandomLengthEnv(), population_env=RandomLengthEnv, **tiny_kwargs(GA, n_eval_episodes=3))
    model.learn(3_000)
    assert model.champion_generation >= 0  # a whole generation ran and crowned a champion
    population, champion, returns = model.population.clone(), model.champion_params.clone(), model.champion_returns.clone()
    steps = model.num_timesteps
    result = model.run_generation(collect_transitions=True, max_steps=24)  # 12 episodes of at most 2 steps
    assert result.cut_by_budget and result.rollout.n_cut > 0
    assert result.n_steps <= 24 and model.num_timesteps == steps + result.n_steps
    assert th.equal(model.population, population)
    assert th.equal(model.champion_params, champion) and th.equal(model.champion_returns, returns)
    # Truncated episodes end as a TimeLimit would end them: done, and a timeout (not a terminal state).
    transitions = result.transitions()
    assert transitions.dones.sum() == model.population_size * 3
    assert np.array_equal(transitions.timeouts, transitions.dones)


@pytest.mark.parametrize("common_random_numbers", [True, False])
def test_common_random_numbers_give_every_individual_the_same_start_states(common_random_numbers):
    model = GA("MlpPolicy", "Pendulum-v1", **tiny_kwargs(GA, n_eval_episodes=2, common_random_numbers=common_random_numbers))
    model.learn(1)  # one generation: the logger and the evaluator exist
    model.population[:] = model.population[0]  # identical individuals: only their start states can tell them apart
    returns = model.run_generation().rollout.returns  # (population_size, n_eval_episodes)
    assert returns[0, 0] != returns[0, 1]  # Pendulum starts at random: the episodes of one individual differ
    if common_random_numbers:
        assert (returns == returns[0]).all()  # ... but episode j is the same episode for every individual
    else:
        assert len(np.unique(returns[:, 0])) == model.population_size


# The GA's default chose better champions at 100k steps; X-DDPG's was chosen by the 300k runs (docs/results.md).
@pytest.mark.parametrize("model_class, default", [(GA, True), (XDDPG, False)])
def test_common_random_numbers_default_and_save_load(model_class, default, tmp_path):
    model = model_class("MlpPolicy", "Pendulum-v1", **tiny_kwargs(model_class, n_eval_episodes=2))
    assert model.common_random_numbers is default
    selection = []
    evaluate = model.population_evaluator.evaluate

    def spy(population, seeds, *args, **kwargs):
        if seeds.shape == (model.population_size, model.n_eval_episodes) and seeds.max() < 2**31:
            selection.append(seeds.copy())
        return evaluate(population, seeds, *args, **kwargs)

    model.population_evaluator.evaluate = spy
    model.learn(6_000)
    assert len(selection) >= 2
    for seeds in selection:
        if default:
            assert (seeds == seeds[0]).all()
        else:
            assert len(np.unique(seeds[:, 0])) == model.population_size
    assert not np.array_equal(selection[0], selection[1])  # new start states every generation
    model.common_random_numbers = not default
    model.save(tmp_path / "model")
    assert model_class.load(tmp_path / "model").common_random_numbers is (not default)


def test_a_model_saved_before_common_random_numbers_loads_with_the_default(tmp_path):
    model = XDDPG("MlpPolicy", "Pendulum-v1", **tiny_kwargs(XDDPG, common_random_numbers=True))
    model.save(tmp_path / "model")
    # A 0.3 zip: the same, without the attribute (SB3 keeps the attributes as JSON in the zip's "data" entry).
    with zipfile.ZipFile(tmp_path / "model.zip") as source, zipfile.ZipFile(tmp_path / "old.zip", "w") as target:
        for item in source.infolist():
            content = source.read(item)
            if item.filename == "data":
                data = json.loads(content)
                del data["common_random_numbers"]
                content = json.dumps(data).encode()
            target.writestr(item, content)
    assert XDDPG.load(tmp_path / "model").common_random_numbers
    assert not XDDPG.load(tmp_path / "old").common_random_numbers  # 0.3's rule, which the model was trained with


class FixedLengthEnv(gym.Env):
    """Episodes of ``length`` steps, reward the action: a long-episode env, as Swimmer's 1,000 steps."""

    observation_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self, length: int = 1_000):
        self.length = length

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(2, np.float32), {}

    def step(self, action):
        self.t += 1
        return np.full(2, self.t / self.length, np.float32), float(action[0]), False, self.t >= self.length, {}


@pytest.mark.slow
@pytest.mark.parametrize("champion_budget", [0.1, 0.3])
def test_the_champion_rule_spends_at_most_its_budget_on_long_episodes(champion_budget):
    # 1,000-step episodes and one fitness episode per individual: held-out episodes every generation cost more than
    # the population's evaluation (the issue measured 45% of the steps on Swimmer).
    kwargs = tiny_kwargs(GA, population_size=10, population_env=FixedLengthEnv)  # one held-out episode per contestant
    model = GA("MlpPolicy", FixedLengthEnv(), **{**kwargs, "champion_budget": champion_budget})
    challenges = []
    model.learn(200_000, callback=lambda _l, _g: challenges.append(bool(model.last_generation.held_out)) or True)
    first_challenge = model.champion_eval_episodes * (model.n_champion_candidates + 1) * 1_000  # crowns the first
    assert model.held_out_timesteps <= champion_budget * model.eval_timesteps + first_challenge
    assert model.held_out_timesteps >= 0.5 * champion_budget * model.eval_timesteps  # the budget is used
    assert 1 < sum(challenges) < len(challenges)  # the champion was challenged again, not every generation
    every_generation = GA("MlpPolicy", FixedLengthEnv(), **{**kwargs, "champion_budget": 1.0})
    every_generation.learn(200_000)
    assert every_generation.held_out_timesteps > 0.25 * every_generation.eval_timesteps  # what the budget prevents


def test_a_cut_held_out_episode_is_logged_as_cut_by_the_budget():
    model = GA("MlpPolicy", "Pendulum-v1", **tiny_kwargs(GA))
    rows = capture_logs(model)
    # Four 200-step episodes fit 900 steps whole; the challenger's held-out episode gets the 100 left, and is cut.
    model.learn(900)
    assert model.generation == 1 and not model.last_generation.cut_by_budget
    assert any(r.n_cut for r in model.last_generation.held_out)
    assert rows[-1]["ga/cut_by_budget"] == 1


@pytest.mark.slow
@pytest.mark.parametrize("model_class", [XDDPG, XTD3])
def test_after_a_learn_that_crowned_no_one_the_champion_is_the_learner_and_learn_says_why(model_class):
    # The package's champion rule: three held-out episodes a row, a tenth of the budget, so that 1,500 steps hold
    # no final challenge (its 3 episodes of 200 steps pass 150).
    kwargs = tiny_kwargs(model_class, generation_freq=1_000, champion_eval_episodes=3, champion_budget=0.1)
    model = model_class("MlpPolicy", "Pendulum-v1", **kwargs)
    with pytest.raises(ValueError, match=r"has no champion: learn\(\) has not been called yet"):
        _ = model.champion
    # A generation costs 4 + 3 * 2 episodes of 200 steps, and the first comes after 1,000 explorer steps.
    message = (
        r"crowned no champion: learn\(\) ran no generation: generations come every 1000 explorer steps and one costs "
        r"about 2000 env steps, so a budget of about 3000 would hold one\. model.champion is the learner's actor"
    )
    with pytest.warns(UserWarning, match=message) as record:
        model.learn(1_500)
    assert_warned_at_caller(record, "crowned no champion")
    assert model.generation == 0 and not model.champion_state.crowned
    obs = np.random.default_rng(0).normal(size=(4, 3)).astype(np.float32)
    np.testing.assert_array_equal(
        model.champion.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0]
    )
    # The budget it named holds one.
    assert model_class("MlpPolicy", "Pendulum-v1", **kwargs).learn(3_000).champion_state.crowned


def test_a_ga_whose_only_generation_was_cut_names_the_reason_where_it_refuses():
    model = GA("MlpPolicy", "Pendulum-v1", **tiny_kwargs(GA))
    message = r"GA.learn\(\) crowned no champion: the budget cut generation 0 \(4 of its 4"
    with pytest.warns(UserWarning, match=message) as record:
        model.learn(500)
    assert_warned_at_caller(record, "crowned no champion")
    with pytest.raises(ValueError, match=r"GA has no champion: the budget cut generation 0.*a budget of about \d+ env steps"):
        _ = model.champion


def test_when_no_return_is_finite_the_warning_says_so_and_the_learner_is_deployed():
    class NaNRewards(gym.Wrapper):
        def step(self, action):
            obs, _, terminated, truncated, info = self.env.step(action)
            return obs, float("nan"), terminated, truncated, info

    env = DummyVecEnv([lambda: NaNRewards(gym.make("Pendulum-v1"))])
    model = XDDPG("MlpPolicy", env, **tiny_kwargs(XDDPG, learning_starts=10_000))
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=RuntimeWarning)  # the memories' own warnings of dropped rewards
        with pytest.warns(UserWarning, match=r"crowned no champion: no individual of generation \d+ had a finite fitness"):
            model.learn(2_500)
    assert model.generation >= 1
    assert th.equal(actor_to_vector(model.champion), actor_to_vector(model.actor))


def short_pendulum():
    return gym.make("Pendulum-v1", max_episode_steps=20)


@pytest.mark.parametrize("model_class", [GA, XDDPG, XTD3])
def test_the_champion_and_an_individual_are_copies_that_share_no_memory_with_the_model(tmp_path, model_class):
    # vector_to_parameters made the actor's parameters views of the champion's vector (and .to(device) copies nothing
    # on the CPU): fine-tuning the actor one got back rewrote the model's champion, and save kept the change.
    model = model_class("MlpPolicy", short_pendulum(), **tiny_kwargs(model_class, evaluator="in_process"))
    model.learn(1_500)
    assert model.champion_state.crowned
    saved, population = model.champion_params.clone(), model.population.clone()
    obs = np.random.default_rng(0).normal(size=(4, 3)).astype(np.float32)
    actions = model.champion.predict(obs, deterministic=True)[0]
    champion = model.champion
    champion.load_state_dict(model.new_actor().state_dict())  # the user fine-tunes their copy
    with th.no_grad():
        for parameter in champion.parameters():
            parameter.mul_(0)
    individual = model.individual(model.population[0])
    with th.no_grad():
        for parameter in individual.parameters():
            parameter.add_(1.0)
    assert th.equal(model.champion_params, saved) and th.equal(model.population, population)
    np.testing.assert_array_equal(model.champion.predict(obs, deterministic=True)[0], actions)
    model.save(tmp_path / "model.zip")
    assert th.equal(model_class.load(tmp_path / "model.zip").champion_params, saved)


@pytest.mark.parametrize("model_class", [GA, XDDPG, XTD3])
def test_after_learn_of_zero_steps_the_warning_and_the_champion_say_the_same(model_class):
    # learn(0) warned "learn() has not been called yet. model.champion is the learner's actor", then model.champion
    # raised "learn() has not been called yet": learn had been called, and ran no generation.
    model = model_class("MlpPolicy", short_pendulum(), **tiny_kwargs(model_class, evaluator="in_process"))
    with pytest.raises(ValueError, match=r"has no champion: learn\(\) has not been called yet"):
        _ = model.champion
    with pytest.warns(UserWarning, match=r"crowned no champion: learn\(\) ran no generation") as record:
        model.learn(0)
    assert not any("has not been called" in str(w.message) for w in record)
    if model_class is GA:  # the GA has no learner: it refuses, with the reason the warning gave
        with pytest.raises(ValueError, match=r"GA has no champion: learn\(\) ran no generation"):
            _ = model.champion
    else:  # the learner's actor, as the warning says
        assert th.equal(actor_to_vector(model.champion), actor_to_vector(model.actor))
