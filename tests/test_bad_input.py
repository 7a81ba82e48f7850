import pytest
from conftest import tiny_kwargs
from stable_baselines3.common.buffers import ReplayBuffer

from sb3_xddpg import AEDDPG, AETD3, GA, XDDPG, XTD3
from sb3_xddpg.common.noise import RandomWalkActionNoise, ScaledActionNoise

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
