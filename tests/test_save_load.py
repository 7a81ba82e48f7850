import json
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import OUTPUT_TOLERANCE, assert_warned_at_caller, tiny_kwargs
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.save_util import load_from_zip_file

from sb3_xddpg import AEDDPG, AETD3, GA, XDDPG, XTD3
from sb3_xddpg.common.evolution import EvolutionaryAlgorithm
from sb3_xddpg.common.population import actor_to_vector

MODEL_CLASSES = [GA, AEDDPG, XDDPG]
# TD3's own settings, none of them TD3's defaults: a load that fell back to the class's defaults would be caught.
TD3_SETTINGS = dict(policy_delay=3, target_policy_noise=0.3, target_noise_clip=0.4)


def learned(model_class, steps=2_400, **overrides):
    model = model_class("MlpPolicy", "Pendulum-v1", **tiny_kwargs(model_class, **overrides))
    model.learn(steps)
    return model


# The TD3 versions run the code of the DDPG ones but their learner's: XTD3 for both (AETD3's run is AEDDPG's cost).
@pytest.mark.slow
@pytest.mark.parametrize("model_class", [*MODEL_CLASSES, XTD3])
def test_save_load_restores_everything(tmp_path, model_class):
    td3 = dict(TD3_SETTINGS, policy_kwargs=dict(net_arch=[16, 16], n_critics=3)) if model_class is XTD3 else {}
    model = learned(model_class, **td3)
    # Randomize the parameters so that a load that silently re-initialised something would be caught.
    with th.no_grad():
        for param in model.policy.parameters():
            param.add_(th.randn_like(param))
    has_population = issubclass(model_class, EvolutionaryAlgorithm)
    if has_population:
        model.population = th.randn_like(model.population)
        model.champion_state.params = th.randn_like(model.champion_state.params)
    obs = np.random.default_rng(0).normal(size=(5, 3)).astype(np.float32)
    actions, _ = model.predict(obs, deterministic=True)
    params = model.get_parameters()

    model.save(tmp_path / "model.zip")
    loaded = model_class.load(tmp_path / "model.zip", env=make_vec_env("Pendulum-v1", n_envs=1))

    new_params = loaded.get_parameters()
    assert params.keys() == new_params.keys()
    for name, state in params.items():
        if name.endswith("optimizer"):
            assert state["param_groups"] == new_params[name]["param_groups"]
            for key, value in state["state"].items():
                for sub, tensor in value.items():
                    assert th.equal(th.as_tensor(tensor), th.as_tensor(new_params[name]["state"][key][sub]))
        else:
            for key, tensor in state.items():
                assert th.equal(tensor, new_params[name][key]), f"{name}.{key}"
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], actions)  # the same, bit for bit
    assert loaded.num_timesteps == model.num_timesteps
    if td3:
        assert {name: getattr(loaded, name) for name in TD3_SETTINGS} == TD3_SETTINGS
        assert len(loaded.critic.q_networks) == len(loaded.critic_target.q_networks) == 3

    if has_population:
        assert th.equal(loaded.population, model.population)
        np.testing.assert_array_equal(loaded.population_fitness.numpy(), model.population_fitness.numpy())
        assert th.equal(loaded.champion_params, model.champion_params)
        assert float(loaded.champion_fitness) == float(model.champion_fitness)
        assert loaded.generation == model.generation and loaded.champion_generation == model.champion_generation
        assert loaded.ga_rng.bit_generator.state == model.ga_rng.bit_generator.state
        np.testing.assert_array_equal(loaded.champion.predict(obs)[0], model.champion.predict(obs)[0])
        # The population is stored as plain tensors, readable with weights_only=True.
        with zipfile.ZipFile(tmp_path / "model.zip") as archive, archive.open("pytorch_variables.pth") as f:
            variables = th.load(f, weights_only=True)
        assert th.equal(variables["population"], model.population)

    # Keep learning where it stopped.
    generation = getattr(loaded, "generation", None)
    loaded.learn(3_000, reset_num_timesteps=False)
    # The budget rule holds for a continued run too: it spends within 5% of the steps it was given.
    assert model.num_timesteps + 0.95 * 3_000 <= loaded.num_timesteps <= model.num_timesteps + 3_000
    if has_population:
        assert loaded.generation > generation


@pytest.mark.parametrize("model_class", [GA, XDDPG])
def test_load_without_env_predicts(tmp_path, model_class):
    model = learned(model_class)
    model.save(tmp_path / "model.zip")
    loaded = model_class.load(tmp_path / "model.zip")
    obs = np.zeros(3, np.float32)
    assert np.allclose(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
    assert th.equal(actor_to_vector(loaded.champion), model.champion_params)


def test_continued_run_equals_uninterrupted_population_sequence(tmp_path):
    """The GA's random generator is saved: a saved-and-loaded GA evolves exactly as one that never stopped."""
    straight = GA("MlpPolicy", "Pendulum-v1", **tiny_kwargs(GA))
    straight.learn(1_600)
    straight.save(tmp_path / "ga.zip")
    resumed = GA.load(tmp_path / "ga.zip", env=make_vec_env("Pendulum-v1"))
    straight.learn(1_600, reset_num_timesteps=False)
    resumed.learn(1_600, reset_num_timesteps=False)
    assert th.equal(straight.population, resumed.population)


@pytest.mark.slow
@pytest.mark.parametrize("model_class", [AEDDPG, XDDPG])
def test_replay_buffer_save_load(tmp_path, model_class):
    model = learned(model_class)
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    sizes = model.replay_buffer.memory_sizes()
    model.replay_buffer = None
    model.load_replay_buffer(tmp_path / "buffer.pkl")
    assert model.replay_buffer.memory_sizes() == sizes
    assert model.replay_buffer.sample(16).observations.shape == (16, 3)


@pytest.mark.parametrize("model_class", [*MODEL_CLASSES, AETD3, XTD3])
def test_a_failed_save_leaves_the_previous_file_intact(tmp_path, model_class):
    import threading

    model = model_class("MlpPolicy", "Pendulum-v1", **tiny_kwargs(model_class))
    path = tmp_path / "model.zip"
    model.save(path)
    before = path.read_bytes()
    model.lock = threading.Lock()  # SB3 cannot pickle it: the save raises halfway through
    with pytest.raises(TypeError, match="pickle"):
        model.save(path)
    assert path.read_bytes() == before  # SB3 alone leaves a 0-byte file here
    assert [p.name for p in tmp_path.iterdir()] == ["model.zip"]  # no temporary file left behind
    del model.lock
    model.save(tmp_path / "other")  # SB3's rule: a path without a suffix gets .zip
    assert (tmp_path / "other.zip").exists()
    model_class.load(tmp_path / "other.zip")


def test_a_population_env_that_cannot_be_pickled_is_left_out_of_the_save_with_a_warning(tmp_path):
    import threading

    lock = threading.Lock()

    def population_env():
        assert lock is not None
        return gym.make("Pendulum-v1")

    model = GA("MlpPolicy", "Pendulum-v1", population_env=population_env, **tiny_kwargs(GA))
    with pytest.warns(UserWarning, match=r"population_env=.* cannot be pickled.*load\(path, population_env=") as record:
        model.save(tmp_path / "model.zip")
    assert_warned_at_caller(record, "cannot be pickled")
    loaded = GA.load(tmp_path / "model.zip", population_env=population_env)
    assert loaded.population_env is population_env
    assert th.equal(loaded.population, model.population)


@pytest.mark.parametrize("model_class", [AEDDPG, XDDPG])
def test_explorer_noise_scales_survive_load_or_are_refused(tmp_path, model_class):
    from sb3_xddpg.common.noise import ExplorerActionNoise

    def envs(n):
        return make_vec_env("Pendulum-v1", n_envs=n)

    kwargs = tiny_kwargs(model_class, explorer_noise_scales=[0.1, 0.1], learning_starts=1_000)
    model_class("MlpPolicy", envs(2), **kwargs).learn(100).save(tmp_path / "model.zip")
    # The same number of envs: the saved scales.
    loaded = model_class.load(tmp_path / "model.zip", env=envs(2)).learn(20)
    assert loaded.explorer_noise_scales == [0.1, 0.1] and loaded.action_noise.scales == [0.1, 0.1]
    # Another number: refused, naming the saved scales, the new number of envs and how to pass new scales.
    with pytest.raises(
        ValueError, match=r"explorer_noise_scales.*3 envs.*got \[0\.1, 0\.1\].*load\(path, env, explorer_noise_scales="
    ):
        model_class.load(tmp_path / "model.zip", env=envs(3))
    # New scales given to load, as keyword or custom object, are the ones used, whatever the number of envs.
    for n, scales in ((3, [0.2, 0.2, 0.2]), (2, [0.3, 0.3])):
        for given in (dict(explorer_noise_scales=scales), dict(custom_objects=dict(explorer_noise_scales=scales))):
            loaded = model_class.load(tmp_path / "model.zip", env=envs(n), **given).learn(20)
            assert isinstance(loaded.action_noise, ExplorerActionNoise) and loaded.action_noise.scales == scales
    loaded = model_class.load(tmp_path / "model.zip", env=envs(3), explorer_noise_scales=None).learn(20)
    assert loaded.action_noise.scales == [0.5, 1.0, 2.0]
    with pytest.raises(ValueError, match=r"explorer_noise_scales\[1\]"):
        model_class.load(tmp_path / "model.zip", env=envs(2), explorer_noise_scales=[0.1, -1.0])
    # set_env keeps the number of envs (SB3's rule, which points to load), and with it the scales.
    model = model_class.load(tmp_path / "model.zip", env=envs(2))
    with pytest.raises(AssertionError, match=r"number of environments.*load\(path, env\)"):
        model.set_env(envs(3))
    model.set_env(envs(2))
    assert model.learn(20).action_noise.scales == [0.1, 0.1]


def test_explorer_action_noise_given_as_action_noise_is_the_scales_setting(tmp_path):
    from stable_baselines3.common.noise import NormalActionNoise

    from sb3_xddpg.common.noise import ExplorerActionNoise

    noise = ExplorerActionNoise(NormalActionNoise(np.zeros(1), np.full(1, 0.1)), [0.3, 0.6])
    with pytest.raises(ValueError, match=r"action_noise is an ExplorerActionNoise with 2 scales.*3 envs"):
        AEDDPG("MlpPolicy", make_vec_env("Pendulum-v1", n_envs=3), action_noise=noise)
    model = AEDDPG("MlpPolicy", make_vec_env("Pendulum-v1", n_envs=2), action_noise=noise, **tiny_kwargs(AEDDPG))
    assert model.explorer_noise_scales == [0.3, 0.6]
    model.save(tmp_path / "model.zip")
    with pytest.raises(ValueError, match=r"explorer_noise_scales.*got \[0\.3, 0\.6\]"):
        AEDDPG.load(tmp_path / "model.zip", env=make_vec_env("Pendulum-v1", n_envs=3))


FIXTURES = Path(__file__).parent / "data"  # made by tests/data/make_fixture.py with each version's code


@pytest.mark.slow
@pytest.mark.parametrize("stem", sorted(path.stem for path in FIXTURES.glob("*.zip")))
def test_zips_of_earlier_versions_load_and_act_as_they_did(stem):
    expected = json.loads((FIXTURES / f"{stem}.json").read_text())
    model_class = {"ga": GA, "xddpg": XDDPG}[stem.split("_")[0]]
    obs = np.array(expected["obs"], dtype=np.float32)
    for env in (None, make_vec_env("Pendulum-v1")):
        model = model_class.load(FIXTURES / f"{stem}.zip", env=env)
        np.testing.assert_allclose(model.predict(obs, deterministic=True)[0], expected["predict"], **OUTPUT_TOLERANCE)
        champion_actions = model.champion.predict(obs, deterministic=True)[0]
        np.testing.assert_allclose(champion_actions, expected["champion_predict"], **OUTPUT_TOLERANCE)
        assert model.champion_params.tolist() == expected["champion_params"]
        assert float(model.champion_fitness) == expected["champion_fitness"]
        assert model.champion_returns.tolist() == expected["champion_returns"]
        assert model.champion_trial_returns.tolist() == expected["champion_trial_returns"]
        assert model.champion_generation == expected["champion_generation"] >= 0
        assert model.champion_state.held_out  # saved before it was recorded: taken for a held-out champion
        assert model.generation == expected["generation"] and model.num_timesteps == expected["num_timesteps"]
        assert model.population.tolist() == expected["population"]
        fitness = [None if np.isnan(f) else f for f in model.population_fitness.tolist()]
        assert fitness == expected["population_fitness"]
        # Attributes renamed since are taken over from their old names.
        data = load_from_zip_file(FIXTURES / f"{stem}.zip")[0]
        assert "champion_generation" not in vars(model)
        if model_class is XDDPG:
            when = data["last_generation_explorer_timesteps"]
            assert model.explorer_timesteps_at_last_generation == when > 0
            assert "last_generation_explorer_timesteps" not in vars(model)
            # Saved before the bridges: it trains on without them, as it was trained, not with today's defaults.
            assert (model.guided_fraction, model.elite_pull, model.guided_patience, model.pull_target) == (
                0.0, 0.0, 0, "champion",
            )  # fmt: skip
    if model_class is XDDPG:  # unless the bridges are given to load
        given = model_class.load(FIXTURES / f"{stem}.zip", guided_fraction=0.25, elite_pull=0.3)
        assert (given.guided_fraction, given.elite_pull) == (0.25, 0.3)
    # It keeps learning where it stopped.
    model.learn(3_000, reset_num_timesteps=False)
    assert model.generation > expected["generation"] and model.num_timesteps > expected["num_timesteps"]


@pytest.mark.parametrize("version", ["0.5.0", "0.6.0.dev0"])
def test_a_setting_an_older_file_lacks_given_in_custom_objects_wins_as_given_as_a_keyword(version):
    # SB3 replaces only the values a file holds by custom_objects: guided_fraction=0.5 there read 0.0 (the value the
    # file was trained with), while the keyword gave 0.5.
    path = FIXTURES / f"xddpg_{version}.zip"
    for given in (
        dict(guided_fraction=0.5, prescreen_candidates=3),
        dict(custom_objects=dict(guided_fraction=0.5, prescreen_candidates=3)),
    ):
        model = XDDPG.load(path, **given)
        assert (model.guided_fraction, model.prescreen_candidates) == (0.5, 3)
        assert model.elite_pull == 0.0  # what it was trained with, where nothing is given
    with pytest.raises(ValueError, match="guided_fraction"):  # and checked as given to the constructor
        XDDPG.load(path, custom_objects=dict(guided_fraction=2.0))


@pytest.mark.parametrize("stem", ["ga_0.5.0", "ga_0.6.0.dev0", "xddpg_0.5.0", "xddpg_0.6.0.dev0"])
def test_origins_a_file_saved_before_they_were_kept_are_unknown(stem):
    # They read "initial", so that the next generation logged wrong ga/elites_* and ga/champion_origin.
    from conftest import capture_logs

    from sb3_xddpg.common.results import UNKNOWN

    model_class = {"ga": GA, "xddpg": XDDPG}[stem.split("_")[0]]
    model = model_class.load(FIXTURES / f"{stem}.zip", env=make_vec_env("Pendulum-v1"), evaluator="in_process")
    assert (model.search.origins == UNKNOWN).all() and model.search.champion_origin == UNKNOWN
    crowned_in_the_file = model.champion_generation
    rows = capture_logs(model)
    model.learn(4_000, reset_num_timesteps=False)
    logged = [row for row in rows if "ga/elites_unknown" in row]
    assert logged and all(row["ga/elites_initial"] == 0.0 for row in logged)
    assert logged[0]["ga/elites_unknown"] > 0  # the first generation's elites are rows of the file
    for row in logged:  # while the file's champion holds the title, where it came from is unknown
        if row["ga/champion_generation"] == crowned_in_the_file:
            assert row["ga/champion_origin"] == "unknown"
