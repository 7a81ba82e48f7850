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
