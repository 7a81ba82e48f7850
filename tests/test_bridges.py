"""The bridges back from the population to the learner: critic-guided and critic-screened offspring, and the learner's
pull toward the elite."""

from dataclasses import replace
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import assert_warned_at_caller, capture_logs, tiny_kwargs

from sb3_xddpg import XDDPG, XTD3
from sb3_xddpg.common.champion import Champion
from sb3_xddpg.common.genetic import rank_fitness, reproduce, screen_offspring
from sb3_xddpg.common.population import actor_to_vector, vector_to_actor
from sb3_xddpg.common.results import GUIDED, ORIGINS, Duel
from sb3_xddpg.xtd3.bridges import beaten_by_champion, beaten_by_elite, beaten_in_duel, non_finite_networks

OPTIMUM = 0.5


class QuadraticBandit(gym.Env):
    """One step, one action: the return is ``-(a - 0.5)^2``, so the exact Q of any action is known."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(1, np.float32), {}

    def step(self, action):
        return np.zeros(1, np.float32), -float((action[0] - OPTIMUM) ** 2), True, False, {}


def bandit_model(model_class, **overrides):
    env = gym.wrappers.TimeLimit(QuadraticBandit(), max_episode_steps=1)
    kwargs = tiny_kwargs(model_class, population_size=10, elite_fraction=0.2, generation_freq=50, learning_starts=20)
    kwargs.update(overrides)
    return model_class("MlpPolicy", env, evaluator="in_process", **kwargs)


def set_critic(model, sign):
    """Replace the learner's first critic by the exact Q of the bandit (sign 1) or its opposite (sign -1)."""
    model.critic.q1_forward = lambda obs, actions: -sign * ((actions - OPTIMUM) ** 2).sum(dim=1, keepdim=True)


def actions_of(model, rows):
    obs = th.zeros((1, 1))
    actor = model.new_actor()
    out = []
    for row in rows:
        vector_to_actor(row, actor)
        with th.no_grad():
            out.append(float(actor(obs)[0, 0]))
    return np.array(out)


@pytest.mark.parametrize("model_class", [XDDPG, XTD3])
def test_guided_offspring_climb_an_exact_critic(model_class):
    model = bandit_model(model_class, guided_steps=30, guided_learning_rate=0.01)
    model.learn(60)  # fills the replay
    set_critic(model, sign=1)
    rows = model.population[2:6].clone()
    before = np.abs(actions_of(model, rows) - OPTIMUM)
    after = np.abs(actions_of(model, model.bridge.train_on_critic(rows)) - OPTIMUM)
    assert (after < 0.25 * before).all()  # each guided child is at least four times closer to the optimum
    critic = [p.detach().clone() for p in model.critic.parameters()]
    model.bridge.train_on_critic(rows)
    assert all(th.equal(a, b) for a, b in zip(critic, model.critic.parameters(), strict=True))  # the critic does not learn
    assert all(p.requires_grad for p in model.critic.parameters())


def test_the_guided_rows_are_offspring_and_marked_guided():
    model = bandit_model(XDDPG)
    model.learn(1)
    rows = model.search.guide_offspring(lambda params: params + 1.0, 0.5)
    # 10 rows, 2 elites, the last row left to the injected actor: 7 offspring, round(3.5) = 4 guided.
    assert rows == ([2, 3, 4, 5], [])
    assert [ORIGINS[o] for o in model.search.origins] == ["initial"] * 2 + ["guided"] * 4 + ["initial"] * 4
    assert model.search.guide_offspring(lambda params: params, 0.0) == ([], [])


def test_a_guided_row_trained_to_non_finite_parameters_keeps_its_own():
    model = bandit_model(XDDPG)
    model.learn(1)
    before = model.population.clone()

    def train(params):  # the second and fourth rows overflow, as steps of a far too large learning rate make them
        params = params + 1.0
        params[1, 0], params[3, -1] = th.nan, th.inf
        return params

    assert model.search.guide_offspring(train, 0.5) == ([2, 4], [3, 5])
    assert th.equal(model.population[[2, 4]], before[[2, 4]] + 1.0)
    assert th.equal(model.population[[3, 5]], before[[3, 5]])  # crossover's and mutation's, evaluated as such
    assert th.isfinite(model.population).all()
    assert [ORIGINS[o] for o in model.search.origins[2:6]] == ["guided", "initial", "guided", "initial"]


def test_guided_offspring_a_too_large_learning_rate_overflows_are_counted_and_warned_about():
    # On Pendulum, steps of 1e30 overflow the guided actors' parameters to infinity or NaN.
    kwargs = tiny_kwargs(XDDPG, generation_freq=400, guided_fraction=1.0, guided_learning_rate=1e30, guided_patience=0)
    model = XDDPG("MlpPolicy", "Pendulum-v1", **kwargs)
    rows = capture_logs(model)
    with pytest.warns(RuntimeWarning, match=r"non-finite parameters.*guided_learning_rate \(1e\+30\)") as record:
        model.learn(3_000)
    assert_warned_at_caller(record, "non-finite parameters")
    assert model.generation >= 1 and max(row.get("ga/guided_non_finite", 0) for row in rows) >= 1
    assert th.isfinite(model.population).all()
    assert model.replay_buffer.n_non_finite["genetic"] == 0  # no overflowed actor was evaluated


@pytest.mark.parametrize("value", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_networks_names_each_network_with_a_non_finite_parameter(value):
    actor, critic = th.nn.Linear(3, 2), th.nn.Sequential(th.nn.Linear(3, 4), th.nn.Linear(4, 1))
    assert non_finite_networks(actor=actor, critic=critic) == []
    with th.no_grad():
        critic[1].bias[0] = value
    assert non_finite_networks(actor=actor, critic=critic) == ["critic"]
    with th.no_grad():
        actor.weight[1, 2] = value
    assert non_finite_networks(actor=actor, critic=critic) == ["actor", "critic"]


def test_selection_drops_offspring_a_wrong_critic_misled():
    model = bandit_model(XDDPG, guided_fraction=0.5, guided_steps=30, guided_learning_rate=0.05, guided_patience=0)
    model.learn(60)
    set_critic(model, sign=-1)  # it rates the worst actions best
    results = []
    finish = model.finish_generation
    model.finish_generation = lambda *a, **k: results.append(finish(*a, **k)) or results[-1]
    model.learn(600, reset_num_timesteps=False)
    assert len(results) >= 3
    for result in results:
        guided = result.origins == GUIDED
        assert guided.sum() == 4
        assert (result.fitness[guided] < np.median(result.fitness)).all()  # misled: far from the optimum
        assert not (result.origins[result.elites.numpy()] == GUIDED).any()  # and never an elite


def guided_counts(results, n_elites=2):
    """:return: How many offspring rows were guided in each generation of ``results``"""
    return [int((result.origins[n_elites:] == GUIDED).sum()) for result in results]


def test_a_guided_share_that_makes_no_elite_falls_to_one_probe_row():
    model = bandit_model(XDDPG, guided_fraction=0.5, guided_steps=30, guided_learning_rate=0.05, guided_patience=2)
    model.learn(60)
    set_critic(model, sign=-1)  # misled: no guided row is ever an elite (see the test above)
    results = []
    finish = model.finish_generation
    model.finish_generation = lambda *a, **k: results.append(finish(*a, **k)) or results[-1]
    model.learn(400, reset_num_timesteps=False)
    counts = guided_counts(results)
    assert len(counts) >= 4
    # Two generations of the full share (4 of the 7 offspring rows) without a guided elite, then the probe alone.
    assert counts == [4, 4] + [1] * (len(counts) - 2)
    assert model.search.generations_without_guided_elite == len(counts)
    assert not any((result.origins[result.elites.numpy()] == GUIDED).any() for result in results)


def test_a_probe_that_becomes_an_elite_brings_the_guided_share_back():
    model = bandit_model(XDDPG, guided_fraction=0.5, guided_steps=30, guided_learning_rate=0.05, guided_patience=2)
    model.learn(60)
    set_critic(model, sign=1)  # exact: a guided row climbs to the optimum
    model.search.generations_without_guided_elite = 2  # as if the critic had misled until now
    far = constant_actor(model, -0.9)
    model.search.population[:] = far  # every row, the elites' included, far from the optimum
    vector_to_actor(far, model.actor)

    def generation():  # as run_scheduled_generation runs one
        model.search.guide_offspring(model.bridge.train_on_critic, model.guided_fraction, patience=model.guided_patience)
        return model.run_generation(actor_to_vector(model.actor))

    probed = generation()
    assert guided_counts([probed]) == [1]  # the probe alone
    assert (probed.origins[probed.elites.numpy()] == GUIDED).any()  # became an elite
    assert model.search.generations_without_guided_elite == 0
    assert guided_counts([generation()]) == [4]  # so the full share is back


def test_the_learner_is_pulled_toward_a_champion_that_beat_it_and_never_toward_one_that_did_not():
    model = bandit_model(XDDPG, elite_pull=0.25, pull_target="champion")
    model.learn(1)
    model.search.champion.params = th.ones_like(model.search.champion.params)
    own = actor_to_vector(model.actor)
    elite = th.full_like(own, -1.0)[None]  # the elite's outcome is not the champion's business
    lost, won = dict(champion_fitness=-1.0, elite_fitness=1.0), dict(champion_fitness=1.0, elite_fitness=-1.0)
    assert not model.bridge.pull(SimpleNamespace(**lost, injected_fitness=0.0, population=elite))
    assert th.equal(actor_to_vector(model.actor), own)
    assert model.bridge.pull(SimpleNamespace(**won, injected_fitness=0.0, population=elite))
    assert th.allclose(actor_to_vector(model.actor), 0.75 * own + 0.25, rtol=1e-5, atol=1e-6)
    model.elite_pull = 0.0
    model.learn(1, reset_num_timesteps=False)  # the bridge takes the settings of each learn
    pulled = actor_to_vector(model.actor)
    model.bridge.pull(SimpleNamespace(champion_fitness=1.0, elite_fitness=1.0, injected_fitness=0.0, population=elite))
    assert th.equal(actor_to_vector(model.actor), pulled)


def test_a_champion_beats_an_individual_only_with_a_higher_held_out_mean_and_never_itself():
    own, other = th.zeros(4), th.ones(4)
    champion = Champion(own)
    assert not champion.beats(other, th.tensor(-1e9, dtype=th.float64))  # none crowned yet
    champion.crown(own, th.tensor([1.0, 2.0], dtype=th.float64), generation=0, held_out=True)  # held-out mean 1.5
    assert champion.beats(other, th.tensor(1.0, dtype=th.float64))
    assert not champion.beats(other, th.tensor(1.5, dtype=th.float64))
    assert not champion.beats(other, th.tensor(2.0, dtype=th.float64))
    assert champion.beats(other, th.tensor(-th.inf, dtype=th.float64))  # a non-finite return ranks below everything
    assert not champion.beats(own.clone(), th.tensor(1.0, dtype=th.float64))  # never itself
    # Crowned on its selection returns (best in history, or the stand-in before a held-out episode fits): biased
    # upward by selection, so it beats no one.
    champion.crown(own, th.tensor([1.0, 2.0], dtype=th.float64), generation=1, held_out=False)
    assert not champion.beats(other, th.tensor(-1e9, dtype=th.float64))
    assert champion.crown_if_fitter(own, th.tensor([9.0], dtype=th.float64), th.tensor(9.0), generation=2)
    assert not champion.held_out and not champion.beats(other, th.tensor(-1e9, dtype=th.float64))


def test_the_best_in_history_champion_never_pulls_the_learner():
    model = bandit_model(XDDPG, elite_pull=0.25, champion_eval_episodes=0, common_random_numbers=False)
    results = []
    finish = model.finish_generation
    model.finish_generation = lambda *a, **k: results.append(finish(*a, **k)) or results[-1]
    model.learn(600)
    assert len(results) >= 3 and model.champion_state.crowned
    assert not any(beaten_by_champion(result) for result in results)


def constant_actor(model, action):
    """:return: The flat parameters of an actor of the model's architecture that plays ``action`` everywhere."""
    actor = model.new_actor()
    last = [module for module in actor.mu if isinstance(module, th.nn.Linear)][-1]
    with th.no_grad():
        last.weight.zero_()
        last.bias.fill_(float(np.arctanh(action)))
    return actor_to_vector(actor)


@pytest.mark.parametrize("model_class", [XDDPG, XTD3])
@pytest.mark.parametrize(("pull_target", "beaten"), [("champion", beaten_by_champion), ("duel", beaten_in_duel)])
def test_a_learner_that_lags_the_champion_is_pulled_toward_it_after_any_generation(model_class, pull_target, beaten):
    model = bandit_model(model_class, elite_pull=0.25, pull_target=pull_target)
    model.learn(60)
    good, bad = constant_actor(model, 0.45), constant_actor(model, -0.9)  # returns -0.0025 and -1.96
    for learner, champion, lags in ((bad, good, True), (good, bad, False)):
        vector_to_actor(learner, model.actor)
        returns = th.tensor([-(((0.45 if lags else -0.9) - OPTIMUM) ** 2)], dtype=th.float64)
        model.search.champion.crown(champion, returns, model.generation, held_out=True)
        result = model.run_generation(actor_to_vector(model.actor))
        assert beaten(result) is lags
        # The injected actor played its held-out trial against the champion: it lost it, or won it and was crowned.
        assert th.equal(model.search.champion.params, champion if lags else learner)
        model.bridge.pull(result)
        expected = 0.75 * learner + 0.25 * champion if lags else learner
        assert th.allclose(actor_to_vector(model.actor), expected, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("model_class", [XDDPG, XTD3])
def test_a_learner_that_lags_the_last_generations_fittest_is_pulled_toward_it(model_class):
    model = bandit_model(model_class, elite_pull=0.25, pull_target="elite")
    model.learn(150)
    assert model.generation >= 1  # so that the first row is the last selection's fittest
    good, bad = constant_actor(model, 0.45), constant_actor(model, -0.9)  # returns -0.0025 and -1.96
    # The champion plays no part: one that would beat every learner is crowned, and followed only by "champion".
    best = constant_actor(model, OPTIMUM)
    model.search.champion.crown(best, th.tensor([0.0], dtype=th.float64), model.generation, held_out=True)
    for learner, elite, lags in ((bad, good, True), (good, bad, False)):
        vector_to_actor(learner, model.actor)
        model.search.population[0] = elite  # the first row: the last selection's fittest
        result = model.run_generation(actor_to_vector(model.actor))
        assert beaten_by_elite(result) is lags
        model.bridge.pull(result)
        expected = 0.75 * learner + 0.25 * elite if lags else learner
        assert th.allclose(actor_to_vector(model.actor), expected, rtol=1e-5, atol=1e-6)


def test_the_duel_says_the_champion_beat_a_challenger_only_on_a_higher_trial_mean():
    duel = Duel([], trial_episodes=3, trial_means=np.array([1.0, 2.0, -np.inf]), champion_trial_mean=1.5)
    assert duel.champion_beat(0) and not duel.champion_beat(1) and duel.champion_beat(2)
    duel = replace(duel, crowned=1, champion_trial_mean=2.0)  # the new champion is challenger 1: it beat 0, not itself
    assert duel.champion_beat(0) and not duel.champion_beat(1)
    assert not Duel([], trial_episodes=0, trial_means=np.zeros(0)).champion_beat(0)  # a trial that decided nothing


def test_a_generation_without_a_duel_pulls_no_one_toward_the_champion():
    model = bandit_model(XDDPG, elite_pull=0.25, pull_target="duel", champion_budget=1e-6)
    model.learn(60)
    model.search.champion.crown(constant_actor(model, 0.45), th.tensor([0.0], dtype=th.float64), model.generation,
                                held_out=True)  # fmt: skip
    vector_to_actor(constant_actor(model, -0.9), model.actor)
    result = model.run_generation(actor_to_vector(model.actor))
    assert result.held_out == [] and beaten_by_champion(result)  # no duel: only the estimate says the champion is better
    assert not beaten_in_duel(result)


def test_the_first_generation_has_no_elite_to_pull_toward():
    model = bandit_model(XDDPG, elite_pull=0.25, pull_target="elite")
    with pytest.warns(UserWarning, match="crowned no champion"):
        model.learn(1)  # sets the model up, runs no generation
    assert model.generation == 0
    model.search.population[0] = constant_actor(model, OPTIMUM)  # an initial row that beats any injected actor
    vector_to_actor(constant_actor(model, -0.9), model.actor)
    result = model.run_generation(actor_to_vector(model.actor))
    assert result.generation == 0 and result.fitness[0] > result.fitness[result.injected_index]
    assert not beaten_by_elite(result)


def test_the_bridges_survive_save_and_load(tmp_path):
    settings = dict(
        guided_fraction=0.25, guided_steps=7, guided_learning_rate=0.02, guided_patience=4, elite_pull=0.3,
        pull_target="duel", prescreen_candidates=3,
    )  # fmt: skip
    model = bandit_model(XDDPG, **settings)
    model.learn(300)
    model.save(tmp_path / "model.zip")
    loaded = XDDPG.load(tmp_path / "model.zip", env=model.get_env())
    assert {name: getattr(loaded, name) for name in settings} == settings
    assert np.array_equal(loaded.search.origins, model.search.origins)
    assert loaded.search.champion_origin == model.search.champion_origin
    model.search.generations_without_guided_elite = 3
    model.save(tmp_path / "model.zip")
    loaded = XDDPG.load(tmp_path / "model.zip", env=model.get_env())
    assert loaded.search.generations_without_guided_elite == 3
    loaded.learn(100, reset_num_timesteps=False)


@pytest.mark.parametrize(
    ("name", "value", "allowed"),
    [
        ("guided_fraction", 1.5, r"in \[0.0, 1.0\], got 1.5"),
        ("guided_steps", 0, r"in \[1, 100000\], got 0"),
        ("guided_learning_rate", 0.0, "> 0.0, got 0.0"),
        ("elite_pull", -0.1, r"in \[0.0, 1.0\], got -0.1"),
        ("prescreen_candidates", 0, r"in \[1, 100\], got 0"),
        ("guided_patience", -1, r"in \[0, 1000\], got -1"),
        ("pull_target", "best", r"be one of \('champion', 'duel', 'elite'\), got 'best'"),
    ],
)
def test_bad_bridge_settings_are_refused_by_name(name, value, allowed):
    with pytest.raises(ValueError, match=rf"{name} must .*{allowed}"):
        bandit_model(XDDPG, **{name: value})


def test_screen_offspring_keeps_the_best_scored_rows_in_order():
    children = th.arange(12.0).reshape(6, 2)
    scores = th.tensor([0.5, th.nan, 3.0, -1.0, 3.0, th.inf])
    assert screen_offspring(children, scores, 3).tolist() == [0, 2, 4]  # not finite: below every finite score
    assert screen_offspring(children, scores, 0).tolist() == []
    with pytest.raises(ValueError, match=r"n_keep must be in \[0, 6\], got 7"):
        screen_offspring(children, scores, 7)
    with pytest.raises(ValueError, match=r"scores must have shape \(6,\)"):
        screen_offspring(children, scores[:5], 2)
    with pytest.raises(ValueError, match="n_candidates must be >= 1, and 1 without a score; got 2"):
        reproduce(children, scores, n_elites=1, tournament_size=2, crossover_prob=0.5, mutation_sigma=0.1,
                  mutation_rate=1.0, rng=np.random.default_rng(0), n_candidates=2)  # fmt: skip


@pytest.mark.parametrize("sign", [1, -1])
def test_prescreening_keeps_the_children_the_critic_scores_highest(sign):
    model = bandit_model(XDDPG, prescreen_candidates=6, learning_starts=20)
    model.learn(10)
    assert model.bridge.screen(True, model.num_timesteps) == {}  # nothing before learning_starts
    assert model.logger.name_to_value["ga/prescreened"] == 0
    model.learn(50, reset_num_timesteps=False)
    set_critic(model, sign)
    screen = model.bridge.screen(True, model.num_timesteps)
    assert screen["n_candidates"] == 6 and model.logger.name_to_value["ga/prescreened"] == 1
    scored = []

    def score(children):
        scored.append(children)
        return screen["score"](children)

    population = model.population.clone()
    fitness = rank_fitness(th.as_tensor(-np.abs(actions_of(model, population) - OPTIMUM)))
    next_population, _, parents = reproduce(
        population, fitness, n_elites=2, tournament_size=3, crossover_prob=0.5, mutation_sigma=0.3, mutation_rate=1.0,
        rng=np.random.default_rng(0), n_candidates=6, score=score,
    )  # fmt: skip
    (candidates,) = scored
    assert len(candidates) == 6 * 8  # six per offspring row
    candidate_q = -((actions_of(model, candidates) - OPTIMUM) ** 2)
    np.testing.assert_allclose(screen["score"](candidates).numpy(), sign * candidate_q, rtol=1e-4, atol=1e-6)
    kept_q = -((actions_of(model, next_population[2:]) - OPTIMUM) ** 2)
    # The critic's eight best of the 48, so the best or the worst by the real Q, as the critic is right or reversed.
    expected = np.sort(candidate_q)[::-1][:8] if sign == 1 else np.sort(candidate_q)[:8]
    np.testing.assert_allclose(np.sort(kept_q), np.sort(expected), rtol=1e-4, atol=1e-6)
    first_parent_fitness = fitness[parents[:, 0]]
    assert (first_parent_fitness[:-1] >= first_parent_fitness[1:]).all()  # still the weakest parent's child last


def test_generations_are_prescreened_once_the_critic_learns():
    model = bandit_model(XDDPG, prescreen_candidates=4, learning_starts=120)  # the first generation comes at 50
    results = []
    finish = model.search.finish_generation
    model.search.finish_generation = lambda *a, **k: results.append((a, k, finish(*a, **k))) or results[-1][2]
    model.learn(600)
    screened = [a for a, _, _ in results if a[5] == 4]  # n_candidates
    assert screened and len(screened) < len(results)  # screened once the critic learns, not before learning_starts


@pytest.mark.parametrize("model_class", [XDDPG, XTD3])
def test_guided_offspring_take_more_steps_after_a_longer_generation(model_class):
    model = bandit_model(model_class, guided_steps=5, guided_steps_per_step=0.5)
    assert model.bridge.guided_steps(0) == 5 and model.bridge.guided_steps(41) == 5 + 20
    rows = capture_logs(model)
    model.learn(150)
    logged = [row["ga/guided_steps"] for row in rows if "ga/guided_steps" in row]
    # Before the first generation no steps are known; after it each generation's steps add to every guided row's.
    assert len(logged) >= 2 and logged[0] >= 5 and all(steps > 5 for steps in logged[1:])


@pytest.mark.parametrize("value", [-0.5, 10.5, float("nan"), True])
def test_guided_steps_per_step_is_checked(value):
    with pytest.raises(ValueError, match=rf"guided_steps_per_step must be a finite number in \[0.0, 10.0\], got {value!r}"):
        bandit_model(XDDPG, guided_steps_per_step=value)
