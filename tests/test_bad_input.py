import pytest
import torch as th
from conftest import tiny_kwargs
from stable_baselines3.common.buffers import ReplayBuffer

from sb3_xddpg import AEDDPG, AETD3, GA, XDDPG, XTD3
from sb3_xddpg.common.noise import RandomWalkActionNoise, ScaledActionNoise
from sb3_xddpg.common.results import ORIGINS

GENETIC_CASES = [
    (dict(population_size=1), "population_size"),
    (dict(n_eval_episodes=0), "n_eval_episodes"),
    (dict(elite_fraction=1.0), "elite_fraction"),
    (dict(elite_fraction=-0.1), "elite_fraction"),
    (dict(population_size=4, elite_fraction=0.9), "elite_fraction"),  # round(3.6) = 4 elites: no offspring
    (dict(population_size=4, tournament_size=5), "tournament_size"),
    (dict(tournament_size=0), "tournament_size"),
    (dict(mutation_sigma=-0.01), "mutation_sigma"),
    (dict(mutation_rate=1.5), "mutation_rate"),
    (dict(crossover_prob=-0.5), "crossover_prob"),
    # Non-finite floats pass a plain range check (nan < 0 is False); wrong types fail deep inside, or late.
    (dict(mutation_sigma=float("inf")), "mutation_sigma"),
    (dict(mutation_rate=float("nan")), "mutation_rate"),
    (dict(elite_fraction=float("nan")), "elite_fraction"),
    (dict(population_size=10.0), "population_size"),
    (dict(population_size="10"), "population_size"),
    (dict(population_size=True), "population_size"),
    (dict(n_eval_episodes=1.5), "n_eval_episodes"),
    (dict(tournament_size=2.5), "tournament_size"),
    (dict(n_eval_workers=2.5), "n_eval_workers"),
    (dict(n_champion_candidates=0), "n_champion_candidates"),
    (dict(champion_eval_episodes=-1), "champion_eval_episodes"),
    (dict(champion_budget=0.0), r"champion_budget.*champion_eval_episodes=0"),
    (dict(champion_budget=1.5), "champion_budget"),
    (dict(champion_budget=float("nan")), "champion_budget"),
    (dict(common_random_numbers="False"), "common_random_numbers"),  # a non-empty string would read as True
    (dict(common_random_numbers=1), "common_random_numbers"),
]

MEMORY_CASES = [
    (dict(episodic_fraction=1.2), "episodic_fraction"),
    (dict(episodic_buffer_size=0, episodic_fraction=0.1), "episodic_fraction"),
    (dict(episodic_buffer_size=-5), "episodic_buffer_size"),
    (dict(episodic_return_quantile=-0.1), "episodic_return_quantile"),
    (dict(replay_buffer_class=ReplayBuffer), "replay_buffer_class"),
    (dict(replay_buffer_kwargs=dict(episodic_fraction=0.2)), "replay_buffer_kwargs"),
    (dict(n_steps=3), "n_steps"),
    (dict(explorer_noise_scales=[1.0, 2.0]), "explorer_noise_scales"),
    (dict(explorer_noise_scales=[-1.0]), "explorer_noise_scales"),
    (dict(explorer_noise_scales=[float("nan")]), "explorer_noise_scales\\[0\\]"),
    (dict(episodic_return_quantile=float("nan")), "episodic_return_quantile"),
    (dict(episodic_fraction=float("nan")), "episodic_fraction"),
    (dict(batch_size=0), "batch_size"),
    (dict(buffer_size=0), "buffer_size must be"),  # not the genetic memory's derived size
    (dict(learning_starts=-1), "learning_starts"),
]

XDDPG_CASES = [
    (dict(genetic_fraction=1.1), "genetic_fraction"),
    (dict(genetic_fraction=-0.2), "genetic_fraction"),
    (dict(genetic_fraction=0.6, episodic_fraction=0.5), "genetic_fraction \\+ episodic_fraction"),
    (dict(genetic_buffer_size=0, genetic_fraction=0.3), "genetic_fraction"),
    (dict(generation_freq=0), "generation_freq"),
    (dict(generation_freq=200, generation_freq_bounds=(300, 800)), "generation_freq_bounds=\\(300, 800\\) must hold"),
    (dict(generation_freq_bounds=(0, 800)), "generation_freq_bounds\\[0\\]"),
    (dict(generation_freq_bounds=(100,)), "generation_freq_bounds must be None or \\(low, high\\)"),
    (dict(genetic_updates_per_step=float("nan")), "genetic_updates_per_step"),
    (dict(genetic_buffer_size=2.5), "genetic_buffer_size"),
    (dict(genetic_fraction=float("nan")), "genetic_fraction"),
]


@pytest.mark.parametrize("model_class", [GA, XDDPG, XTD3])
@pytest.mark.parametrize("kwargs, parameter", GENETIC_CASES)
def test_bad_genetic_settings(model_class, kwargs, parameter):
    with pytest.raises(ValueError, match=parameter):
        model_class("MlpPolicy", "Pendulum-v1", **{**tiny_kwargs(model_class), **kwargs})


@pytest.mark.parametrize("model_class", [AEDDPG, XDDPG, AETD3, XTD3])
@pytest.mark.parametrize("kwargs, parameter", MEMORY_CASES)
def test_bad_memory_settings(model_class, kwargs, parameter):
    with pytest.raises(ValueError, match=parameter):
        model_class("MlpPolicy", "Pendulum-v1", **{**tiny_kwargs(model_class), **kwargs})


@pytest.mark.parametrize("model_class", [XDDPG, XTD3])
@pytest.mark.parametrize("kwargs, parameter", XDDPG_CASES)
def test_bad_xddpg_settings(model_class, kwargs, parameter):
    with pytest.raises(ValueError, match=parameter):
        model_class("MlpPolicy", "Pendulum-v1", **{**tiny_kwargs(model_class), **kwargs})


@pytest.mark.parametrize("model_class", [GA, AEDDPG, XDDPG, AETD3, XTD3])
def test_non_box_action_space(model_class):
    with pytest.raises(ValueError, match=r"action space must be a gymnasium\.spaces\.Box"):
        model_class("MlpPolicy", "CartPole-v1")


def test_population_env_must_be_an_id_or_a_function():
    # Envs without a spec are copied (tests/test_drop_in.py); a population_env of another kind is refused at once.
    with pytest.raises(ValueError, match="population_env must be an env id, a callable"):
        GA("MlpPolicy", "Pendulum-v1", population_env=42, **tiny_kwargs(GA))


def test_bad_noise_and_callback_settings():
    with pytest.raises(ValueError, match="sigma"):
        RandomWalkActionNoise([0.0], [-1.0])
    with pytest.raises(ValueError, match="bound"):
        RandomWalkActionNoise([0.0], [0.1], bound=0.0)
    with pytest.raises(ValueError, match="scale"):
        ScaledActionNoise(RandomWalkActionNoise([0.0], [0.1]), -2.0)
    with pytest.raises(ValueError, match="generation_freq"):
        XDDPG("MlpPolicy", "Pendulum-v1", generation_freq=0)


def test_ga_refuses_a_policy_that_is_not_a_ga_policy():
    from stable_baselines3.td3.policies import TD3Policy

    with pytest.raises(ValueError, match="policy must be a GAPolicy"):
        GA(TD3Policy, "Pendulum-v1", **tiny_kwargs(GA))


def test_the_command_line_without_the_zoo_says_how_to_install_it(monkeypatch):
    import importlib.util

    from sb3_xddpg import cli

    real_find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "rl_zoo3" else real_find_spec(name, *a))
    with pytest.raises(SystemExit, match=r"pip install 'sb3-xddpg\[zoo\]'"):
        cli.main(["train", "--env", "Pendulum-v1"])


@pytest.mark.parametrize(
    "key, reason",
    [("n_critics", "a GA has no critic"), ("optimizer_class", "no gradient steps"), ("net_archh", "no such argument")],
)
def test_ga_refuses_a_policy_kwargs_key_its_policy_does_not_take(key, reason):
    # XDDPG's policy_kwargs may hold n_critics (as SB3's DDPG's): a GA given the same refuses it by name, not with a
    # TypeError from the policy's constructor, and does not drop it silently.
    policy_kwargs = dict(net_arch=[16], **{key: 1})
    with pytest.raises(ValueError, match=rf"policy_kwargs\['{key}'\] is not an argument of the GA's policy: .*{reason}"):
        GA("MlpPolicy", "Pendulum-v1", **tiny_kwargs(GA, policy_kwargs=policy_kwargs))


# Every setting load takes is checked as the constructor checks it (issue 32): a value given to load as a keyword or in
# custom_objects bypasses the constructor, and must be refused as the constructor refuses it, by name.
POPULATION_CLASSES = (GA, XDDPG, XTD3)
LEARNER_CLASSES = (AEDDPG, AETD3, XDDPG, XTD3)
HYBRID_CLASSES = (XDDPG, XTD3)
LOAD_CASES = [
    (POPULATION_CLASSES, "population_size", 1, "population_size"),
    (POPULATION_CLASSES, "eval_timeout", 0.0, "eval_timeout"),
    (POPULATION_CLASSES, "n_eval_workers", 0, "n_eval_workers"),
    (LEARNER_CLASSES, "batch_size", 0, "batch_size"),
    (LEARNER_CLASSES, "learning_starts", -1, "learning_starts"),
    (LEARNER_CLASSES, "buffer_size", 0, "buffer_size must be"),
    (LEARNER_CLASSES, "n_steps", 3, "n_steps"),
    (LEARNER_CLASSES, "replay_buffer_class", ReplayBuffer, "replay_buffer_class"),
    (LEARNER_CLASSES, "episodic_fraction", 1.2, "episodic_fraction"),
    (LEARNER_CLASSES, "explorer_noise_scales", [-1.0], "explorer_noise_scales"),
    (HYBRID_CLASSES, "generation_freq", 0, "generation_freq"),
    (HYBRID_CLASSES, "generation_freq", 2.5, "generation_freq"),
    (HYBRID_CLASSES, "genetic_updates_per_step", -1.0, "genetic_updates_per_step"),
    (HYBRID_CLASSES, "generation_freq_bounds", (0, 800), r"generation_freq_bounds\[0\]"),
    (HYBRID_CLASSES, "async_generations", "yes", "async_generations"),
    (HYBRID_CLASSES, "genetic_fraction", 1.1, "genetic_fraction"),
]


@pytest.fixture(scope="module")
def saved_models(tmp_path_factory):
    """:return: A function giving the path of a saved model of a class (made once per class)"""
    paths = {}

    def saved(model_class):
        if model_class not in paths:
            paths[model_class] = tmp_path_factory.mktemp(model_class.__name__) / "model.zip"
            model_class("MlpPolicy", "Pendulum-v1", **tiny_kwargs(model_class)).save(paths[model_class])
        return paths[model_class]

    return saved


@pytest.mark.parametrize("given", ["keyword", "custom_objects"])
@pytest.mark.parametrize(
    "model_class, name, value, parameter",
    [(cls, name, value, parameter) for classes, name, value, parameter in LOAD_CASES for cls in classes],
    ids=lambda x: x.__name__ if isinstance(x, type) else None if isinstance(x, str) else repr(x),
)
def test_load_checks_every_setting_as_the_constructor(saved_models, given, model_class, name, value, parameter):
    import gymnasium as gym

    from sb3_xddpg import SplitReplayBuffer

    path = saved_models(model_class)
    settings = {name: value} if given == "keyword" else {"custom_objects": {name: value}}
    with pytest.raises(ValueError, match=parameter):
        model_class.load(path, env=gym.make("Pendulum-v1"), **settings)
    # The same file loads with a good value, given the same way.
    good = dict(population_size=4, eval_timeout=5.0, n_eval_workers=1, batch_size=8, learning_starts=0)
    good.update(buffer_size=1_000, n_steps=1, replay_buffer_class=SplitReplayBuffer, episodic_fraction=0.2)
    good.update(explorer_noise_scales=[1.5], generation_freq=300, genetic_updates_per_step=0.5)
    good.update(generation_freq_bounds=(100, 800), async_generations=False, genetic_fraction=0.2)
    settings = {name: good[name]} if given == "keyword" else {"custom_objects": {name: good[name]}}
    assert getattr(model_class.load(path, env=gym.make("Pendulum-v1"), **settings), name) == good[name]


@pytest.mark.parametrize("model_class", POPULATION_CLASSES)
def test_eval_timeout_of_zero_is_refused(model_class):
    # eval_timeout=0.0 was taken, and then every evaluation in workers timed out.
    with pytest.raises(ValueError, match=r"eval_timeout \(or None: no limit\) must be a finite number > 0"):
        model_class("MlpPolicy", "Pendulum-v1", **tiny_kwargs(model_class, eval_timeout=0.0))
    model_class("MlpPolicy", "Pendulum-v1", **tiny_kwargs(model_class, eval_timeout=1e-3))  # any positive time


def test_worker_evaluator_timeout_of_zero_is_refused():
    from stable_baselines3 import DDPG

    from sb3_xddpg.common.evaluation import ProcessEvaluator

    actor = DDPG("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(net_arch=[4])).policy.make_actor()
    with pytest.raises(ValueError, match=r"timeout \(or None: no limit\) must be a finite number > 0"):
        ProcessEvaluator(lambda: None, actor, n_workers=1, timeout=0.0)


def test_a_population_of_another_shape_is_refused():
    import torch as th

    from sb3_xddpg import GA

    model = GA("MlpPolicy", "Pendulum-v1", population_size=4, policy_kwargs=dict(net_arch=[8]), evaluator="in_process")
    rows = model.population.clone()
    model.population = rows + 1.0  # a population of its shape is taken as it is
    assert th.equal(model.population, rows + 1.0)
    for bad in (rows[:3], rows.double(), rows.numpy()):
        with pytest.raises(ValueError, match=r"population must be a float32 tensor of shape \(4, "):
            model.population = bad
    assert th.equal(model.population, rows + 1.0)


# Issue 48: what SB3 users type works, and settings are checked whenever they change.
def short_pendulum():
    import gymnasium as gym

    return gym.make("Pendulum-v1", max_episode_steps=20)


def tiny_model(model_class, **overrides):
    kwargs = tiny_kwargs(model_class, evaluator="in_process", **overrides)
    return model_class("MlpPolicy", short_pendulum(), **kwargs)


@pytest.mark.parametrize("model_class", POPULATION_CLASSES)
@pytest.mark.parametrize("budget", [2e3, "np.float64", "np.int64"])
def test_learn_takes_a_whole_number_budget_as_sb3_does(model_class, budget):
    # learn(2e3) crashed at the first generation, naming max_episode_steps, a setting the user never gave.
    import numpy as np

    budget = {"np.float64": np.float64(2_000.0), "np.int64": np.int64(2_000)}.get(budget, budget)
    model = tiny_model(model_class).learn(total_timesteps=budget)
    assert model.generation > 0 and 1_900 <= model.num_timesteps <= 2_000
    assert type(model._total_timesteps) is int


@pytest.mark.parametrize("model_class", POPULATION_CLASSES)
@pytest.mark.parametrize("budget", [2_000.5, float("nan"), float("inf"), -1, True, "2000"])
def test_learn_refuses_a_budget_that_is_not_a_whole_number_naming_total_timesteps(model_class, budget):
    model = tiny_model(model_class)
    with pytest.raises(ValueError, match=r"total_timesteps must be a whole number of environment steps >= 0.*got"):
        model.learn(budget)
    assert model.num_timesteps == 0 and not model.learn_called  # refused before anything started


# A setting changed after construction is checked where it is used: at the start of every learn, and at save, so that
# the file save writes loads.
CHANGED_AFTER_CONSTRUCTION = [
    (HYBRID_CLASSES, "pull_target", "dual"),  # took the "elite" rule: the dispatch ended in else
    (HYBRID_CLASSES, "elite_pull", 5.0),  # moved the actor 5 times the distance to the champion
    (HYBRID_CLASSES, "guided_fraction", 2.0),  # capped in silence
    (HYBRID_CLASSES, "guided_steps", 0),  # marked rows guided that took no step
    (HYBRID_CLASSES, "guided_patience", "x"),  # failed in the middle of learn
    (HYBRID_CLASSES, "guided_learning_rate", -1.0),
    (HYBRID_CLASSES, "prescreen_candidates", 10**12),
    (HYBRID_CLASSES, "generation_freq", 0),
    (POPULATION_CLASSES, "mutation_sigma", -0.1),
    (POPULATION_CLASSES, "tournament_size", 99),
    (POPULATION_CLASSES, "evaluator", "threads"),
    (POPULATION_CLASSES, "population_env", 42),
    (POPULATION_CLASSES, "population_size", 6),  # kept 4 rows, and the file save wrote did not load
]


@pytest.mark.parametrize(
    "model_class, name, value",
    [(cls, name, value) for classes, name, value in CHANGED_AFTER_CONSTRUCTION for cls in classes],
    ids=lambda x: x.__name__ if isinstance(x, type) else None if isinstance(x, str) else repr(x),
)
def test_a_setting_changed_after_construction_is_refused_by_name_at_learn_and_save(tmp_path, model_class, name, value):
    model = tiny_model(model_class)
    model.save(tmp_path / "model.zip")
    before = (tmp_path / "model.zip").read_bytes()
    setattr(model, name, value)
    with pytest.raises(ValueError, match=name):
        model.learn(100)
    with pytest.raises(ValueError, match=name):
        model.save(tmp_path / "model.zip")
    assert (tmp_path / "model.zip").read_bytes() == before  # the file saved before is intact, and loads
    model_class.load(tmp_path / "model.zip")


def test_a_pull_target_no_rule_knows_is_never_taken_for_one():
    model = tiny_model(XDDPG)
    model.pull_target = "dual"  # learn refuses it before the bridge takes it: the bridge's targets are all known
    with pytest.raises(ValueError, match=r"pull_target must be one of \('champion', 'duel', 'elite'\), got 'dual'"):
        model.learn(10)
    assert model.bridge.settings.pull_target == "duel"


@pytest.mark.parametrize("model_class", POPULATION_CLASSES)
def test_ga_settings_changed_between_learn_calls_are_used_as_after_a_load(tmp_path, model_class):
    # mutation_sigma = 0.0 was ignored until a save and load; now learn uses it, as the loaded model does.
    model = tiny_model(model_class)
    model.learn(400)
    model.crossover_prob, model.mutation_sigma = 0.0, 0.0  # offspring: copies of their first parent
    model.n_champion_candidates = 2  # and the final challenge takes as many elites as a loaded model's would
    model.learn(600, reset_num_timesteps=False)
    last = model.last_generation
    assert last is not None and last.generation > 0
    for row in model.population:
        assert any(th.equal(row, parent) for parent in last.population)
    model.save(tmp_path / "model.zip")
    loaded = model_class.load(tmp_path / "model.zip")
    assert loaded.search.settings == model.search.settings
    assert loaded.budget.n_final_challengers == model.budget.n_final_challengers == 2 + (model_class is not GA)


@pytest.mark.parametrize("model_class", HYBRID_CLASSES)
def test_generation_freq_changed_between_learn_calls_is_used_as_after_a_load(tmp_path, model_class):
    # m.generation_freq = 200 kept the interval at 1000 until a save and load.
    model = tiny_model(model_class, generation_freq=1_000)
    model.generation_freq = 150
    model.learn(400)
    assert model.generation_interval == 150 and model.generation > 0
    model.save(tmp_path / "model.zip")
    assert model_class.load(tmp_path / "model.zip").generation_interval == 150


@pytest.mark.parametrize(
    "name, allowed",
    [
        ("prescreen_candidates", r"in \[1, 100\]"),
        ("guided_steps", r"in \[1, 100000\]"),
        ("guided_patience", r"in \[0, 1000\]"),
    ],
)
@pytest.mark.parametrize("model_class", HYBRID_CLASSES)
def test_settings_that_multiply_a_generations_work_have_an_upper_bound(model_class, name, allowed):
    # 10**12 was accepted: the first generation then ran out of memory building n_offspring * k children.
    with pytest.raises(ValueError, match=rf"{name} must be an integer {allowed}, got 1000000000000"):
        model_class("MlpPolicy", "Pendulum-v1", **tiny_kwargs(model_class, **{name: 10**12}))


# The population setter copies what it is given and refuses what no generation could train on (issue 48).
@pytest.mark.parametrize("model_class", POPULATION_CLASSES)
def test_the_population_setter_copies_and_learn_never_writes_into_the_callers_tensor(model_class):
    source = tiny_model(model_class, seed=1)
    model = tiny_model(model_class)
    model.learn(300)
    given = source.population
    before = given.clone()
    model.population = given  # the setter's stated use: seeding one model from another
    assert model.population is not given
    assert th.isnan(model.population_fitness).all()  # unknown until evaluated, not the old rows' fitness
    assert (model.search.origins == ORIGINS.index("unknown")).all()
    model.learn(700)
    assert model.generation > 0 and th.equal(given, before)  # the guided offspring and the injected actor are b's
    # An expanded view is taken as rows of their own: one write changes one row.
    one = before[:1].expand(len(before), -1)
    model.population = one
    model.population[0, 0] += 1.0
    assert th.equal(model.population[1:], one[1:]) and not th.equal(model.population[0], one[0])


@pytest.mark.parametrize("model_class", POPULATION_CLASSES)
def test_the_population_setter_refuses_what_no_generation_can_train_on(model_class):
    model = tiny_model(model_class)
    rows = model.population.clone()
    meta = th.empty(rows.shape, device="meta")
    with pytest.raises(
        ValueError, match=r"population must be a float32 tensor .*\(not a meta tensor\), got a meta tensor of dtype"
    ):
        model.population = meta
    for value in (float("nan"), float("inf"), 1e30):
        bad = rows.clone()
        bad[2, 5] = value
        with pytest.raises(ValueError, match=r"population must hold finite parameters .* in rows \[2\]"):
            model.population = bad
    assert th.equal(model.population, rows)  # unchanged by what was refused
    # A tensor that requires grad is copied without it, and trains.
    model.population = rows.clone().requires_grad_(True)
    assert not model.population.requires_grad
    model.learn(400)
    assert model.generation > 0
