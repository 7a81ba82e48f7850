"""A run killed with SIGKILL continues from its last checkpoint: SB3's CheckpointCallback for a model, the study
runner's own checkpoints for a benchmark run."""

import glob
import json
import os
import signal
import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import tiny_kwargs

from sb3_xddpg import GA, XDDPG
from sb3_xddpg.common.results import GUIDED

BUDGET = {"GA": 10_000, "XDDPG": 6_000, "XDDPG_bridges": 6_000}
# GA callbacks run once per generation (save every 2 generations, die during the 5th); XDDPG's once per explorer step.
SAVE_FREQ, KILL_AT = {"GA": 2, "XDDPG": 300, "XDDPG_bridges": 200}, {"GA": 5, "XDDPG": 700, "XDDPG_bridges": 500}
# The bridges back from the population, on: critic-guided and critic-screened offspring, the pull toward the elite.
BRIDGES = dict(
    guided_fraction=0.5, guided_steps=5, guided_patience=1, elite_pull=0.2, pull_target="duel", prescreen_candidates=3
)
EXTRA = {"GA": {}, "XDDPG": {}, "XDDPG_bridges": BRIDGES}

TRAIN_AND_DIE = """
import os, signal, sys
import torch as th
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback
from sb3_xddpg import GA, XDDPG
sys.path.insert(0, {tests!r})
from conftest import tiny_kwargs

th.set_num_threads(1)
model_class = GA if {name!r} == "GA" else XDDPG


class Die(BaseCallback):
    def _on_step(self):
        if self.n_calls == {kill_at}:
            os.kill(os.getpid(), signal.SIGKILL)
        return True


model = model_class("MlpPolicy", "Pendulum-v1", **tiny_kwargs(model_class, **{extra!r}))
checkpoint = CheckpointCallback(save_freq={save_freq}, save_path={path!r}, save_replay_buffer=True)
model.learn({budget}, callback=[checkpoint, Die()])
"""


def train_and_die(name: str, path: str) -> None:
    script = TRAIN_AND_DIE.format(
        tests=os.path.dirname(__file__),
        name=name,
        kill_at=KILL_AT[name],
        save_freq=SAVE_FREQ[name],
        path=path,
        budget=BUDGET[name],
        extra=EXTRA[name],
    )
    process = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert process.returncode == -signal.SIGKILL, process.stderr


@pytest.mark.slow
@pytest.mark.parametrize("name", ["GA", "XDDPG", "XDDPG_bridges"])
def test_a_killed_run_resumes_from_sb3_checkpoint_callback(tmp_path, name):
    model_class = GA if name == "GA" else XDDPG
    train_and_die(name, str(tmp_path))
    saved = sorted(glob.glob(str(tmp_path / "rl_model_*_steps.zip")), key=os.path.getmtime)
    assert saved, "no checkpoint was written before the kill"
    model = model_class.load(saved[-1], env=gym.make("Pendulum-v1"))
    if model_class is XDDPG:
        model.load_replay_buffer(saved[-1].replace("rl_model_", "rl_model_replay_buffer_").replace(".zip", ".pkl"))
        assert model.replay_buffer.size() > 0
    saved_steps, saved_generation = model.num_timesteps, model.generation
    assert 0 < saved_steps < BUDGET[name] and saved_generation >= 1
    model.learn(BUDGET[name] - saved_steps, reset_num_timesteps=False)
    assert 0.95 * BUDGET[name] <= model.num_timesteps <= BUDGET[name]
    assert model.generation > saved_generation
    if model_class is XDDPG:
        assert model.num_timesteps == model.explorer_timesteps + model.eval_timesteps
        assert model.eval_timesteps > 0 and model.champion_generation >= 0
        assert {key: getattr(model, key) for key in EXTRA[name]} == EXTRA[name]  # the bridges stay on
        if EXTRA[name]:
            assert (model.last_generation.origins == GUIDED).any()  # the resumed run guided offspring
        return
    # The GA keeps all its randomness in the model (ga_rng): the resumed run is the uninterrupted one, bit for bit.
    th.set_num_threads(1)
    reference = GA("MlpPolicy", "Pendulum-v1", **tiny_kwargs(GA)).learn(BUDGET[name])
    assert model.num_timesteps == reference.num_timesteps and model.generation == reference.generation
    assert th.equal(model.population, reference.population)
    assert th.equal(model.champion_params, reference.champion_params)
    assert th.equal(model.champion_returns, reference.champion_returns)


STUDY_AND_DIE = """
import os, signal
from sb3_xddpg.study import checkpoint
from sb3_xddpg.study.runner import StudyConfig, run_study

save = checkpoint.RunCheckpoint.save
saves = []


def save_then_die(self, model, state):
    save(self, model, state)
    saves.append(model.num_timesteps)
    if {die_when}:
        os.kill(os.getpid(), signal.SIGKILL)


checkpoint.RunCheckpoint.save = save_then_die
run_study(StudyConfig(**{config!r}))
"""


def study_config(algorithm: str, out: str) -> dict:
    return dict(
        env_id="Pendulum-v1", budget=6_000, seeds=[0], algorithms=[algorithm], out=out, net_arch=[16],
        population_size=4, n_eval_episodes=1, n_champion_candidates=1, champion_eval_episodes=1, generation_freq=400,
        learning_starts=200, buffer_size=5_000, batch_size=32, n_explorers=2, eval_freq=1_000, n_curve_episodes=2,
        n_distribution_episodes=2, checkpoint_freq=1_500, verbose=0,
    )  # fmt: skip


def read_rows(path: str) -> list[dict]:
    import csv

    with open(path, newline="") as file:
        return list(csv.DictReader(file))


@pytest.mark.slow
@pytest.mark.parametrize(
    "algorithm, extra",
    [("GA", {}), ("XDDPG", {}), ("XDDPG", BRIDGES), ("XTD3", {}), ("DDPG", {})],
    ids=["GA", "XDDPG", "XDDPG_bridges", "XTD3", "DDPG"],
)
def test_a_killed_study_run_continues_from_its_checkpoint(tmp_path, algorithm, extra):
    from sb3_xddpg.study.runner import StudyConfig, run_study

    killed, whole = str(tmp_path / "killed"), str(tmp_path / "whole")
    config = dict(study_config(algorithm, killed), algorithm_kwargs={algorithm: extra})
    script = textwrap.dedent(STUDY_AND_DIE).format(config=config, die_when="len(saves) == 2")
    process = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert process.returncode == -signal.SIGKILL, process.stderr
    run_dir = os.path.join(killed, "Pendulum-v1", algorithm, "seed_0")
    assert os.path.isdir(os.path.join(run_dir, "checkpoint")) and not os.path.exists(os.path.join(run_dir, "final.json"))

    th.set_num_threads(1)
    final = run_study(StudyConfig(**config))[0]
    assert final["resumed"] and 0.95 * 6_000 <= final["env_steps"] <= 6_000
    assert not os.path.exists(os.path.join(run_dir, "checkpoint"))  # a complete run keeps no checkpoint
    reference = run_study(StudyConfig(**{**config, "out": whole}))[0]
    # The same curve points (rows written after the checkpoint were dropped and played again), the same counts.
    curve = read_rows(os.path.join(run_dir, "curve.csv"))
    reference_curve = read_rows(os.path.join(whole, "Pendulum-v1", algorithm, "seed_0", "curve.csv"))
    assert [(r["timesteps"], r["member"]) for r in curve] == [(r["timesteps"], r["member"]) for r in reference_curve]
    for key in ("env_steps", "eval_steps", "explorer_steps", "generations", "gradient_steps"):
        assert final[key] == reference[key], key
    # The checkpoint holds the generators and the explorers' open episodes: the same run, bit for bit.
    assert [r["mean"] for r in curve] == [r["mean"] for r in reference_curve]
    assert final["distributions"] == reference["distributions"]
    for name in ("distributions.csv", "generations.csv") if algorithm != "DDPG" else ():
        mine = [{k: v for k, v in r.items() if k != "wall_s"} for r in read_rows(os.path.join(run_dir, name))]
        theirs = read_rows(os.path.join(whole, "Pendulum-v1", algorithm, "seed_0", name))
        assert mine == [{k: v for k, v in r.items() if k != "wall_s"} for r in theirs], name


@pytest.mark.slow
def test_a_generation_just_before_the_checkpoint_keeps_its_row(tmp_path):
    # XDDPG runs a generation at the end of a rollout and the checkpoint is written at the start of the next one:
    # the generation's row must be in the files the checkpoint keeps, or the resumed run never writes it.
    from sb3_xddpg.study.runner import StudyConfig, run_study

    config = study_config("XDDPG", str(tmp_path))
    just_after_a_generation = (
        "model.generation >= 1 and model.explorer_timesteps == model.explorer_timesteps_at_last_generation"
    )
    script = textwrap.dedent(STUDY_AND_DIE).format(config=config, die_when=just_after_a_generation)
    process = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert process.returncode == -signal.SIGKILL, process.stderr

    th.set_num_threads(1)
    final = run_study(StudyConfig(**config))[0]
    assert final["resumed"]
    rows = read_rows(os.path.join(str(tmp_path), "Pendulum-v1", "XDDPG", "seed_0", "generations.csv"))
    assert [int(r["generation"]) for r in rows] == list(range(final["generations"]))


def test_a_checkpoint_of_other_settings_is_refused(tmp_path):
    from sb3_xddpg.study.checkpoint import CheckpointState, RunCheckpoint
    from sb3_xddpg.study.runner import StudyConfig, run_one

    config = StudyConfig(**study_config("GA", str(tmp_path)))
    run_dir = config.run_dir("GA", 0)
    os.makedirs(run_dir)
    with open(os.path.join(run_dir, "config.json"), "w") as file:
        json.dump(dict(study_config("GA", str(tmp_path)), population_size=8, algorithm="GA", seed=0), file)
    model = GA("MlpPolicy", "Pendulum-v1", population_size=4, n_eval_episodes=1, policy_kwargs=dict(net_arch=[16]))
    RunCheckpoint(run_dir).save(model, CheckpointState(num_timesteps=0, training_s=0.0, training_cpu_s=0.0))
    with pytest.raises(ValueError, match="checkpoint of a run with other settings"):
        run_one(config, "GA", 0)
    assert np.all([os.path.exists(os.path.join(run_dir, "checkpoint", f)) for f in ("model.zip", "state.pkl")])


@pytest.mark.parametrize("lost", ["model.zip", "replay_buffer.pkl"])
def test_a_checkpoint_that_lost_a_file_is_refused_by_name_and_kept(tmp_path, lost):
    from sb3_xddpg.study.checkpoint import CheckpointState, RunCheckpoint

    model = XDDPG("MlpPolicy", "Pendulum-v1", **tiny_kwargs(XDDPG))
    checkpoint = RunCheckpoint(str(tmp_path))
    checkpoint.save(model, CheckpointState(num_timesteps=0, training_s=0.0, training_cpu_s=0.0))
    os.remove(os.path.join(checkpoint.path, lost))  # a copy of the folder that kept only its small files
    with pytest.raises(ValueError, match=f"incomplete: {lost} missing"):
        checkpoint.load(XDDPG, model.env)
    assert os.path.exists(os.path.join(checkpoint.path, "state.pkl"))


def test_a_checkpoint_written_before_a_setting_existed_continues_with_its_default(tmp_path):
    import dataclasses

    from sb3_xddpg.study.checkpoint import CheckpointState, RunCheckpoint, global_rng_state
    from sb3_xddpg.study.runner import StudyConfig, _start_run

    config = StudyConfig(**study_config("GA", str(tmp_path)))
    run_dir = config.run_dir("GA", 0)
    os.makedirs(run_dir)
    older = dict(dataclasses.asdict(config), algorithm="GA", seed=0)
    del older["algorithm_kwargs"]  # a config.json of a run started before algorithm_kwargs existed
    with open(os.path.join(run_dir, "config.json"), "w") as file:
        json.dump(older, file)
    model = GA("MlpPolicy", "Pendulum-v1", population_size=4, n_eval_episodes=1, policy_kwargs=dict(net_arch=[16]))
    checkpoint = RunCheckpoint(run_dir)
    checkpoint.save(model, CheckpointState(num_timesteps=0, training_s=0.0, training_cpu_s=0.0, rng=global_rng_state()))
    _, state = _start_run(config, "GA", 0, checkpoint)
    assert state is not None  # continued, not refused
    with pytest.raises(ValueError, match="checkpoint of a run with other settings"):
        _start_run(dataclasses.replace(config, algorithm_kwargs={"GA": {"mutation_sigma": 0.1}}), "GA", 0, checkpoint)


def test_algorithm_kwargs_reach_the_model():
    from sb3_xddpg.study.runner import StudyConfig, make_model

    config = StudyConfig(**{**study_config("XDDPG", "unused"), "algorithm_kwargs": {"XDDPG": {"mutation_sigma": 0.123}}})
    assert make_model(config, "XDDPG", 0).mutation_sigma == 0.123
    assert make_model(config, "GA", 0).mutation_sigma != 0.123  # XDDPG's settings only


def loaded_with(last_obs, env):
    """What continue_episodes reads of a model loaded with force_reset=False: its saved observations and its env."""
    from types import SimpleNamespace

    return SimpleNamespace(_last_obs=last_obs, get_env=lambda: env)


@pytest.mark.parametrize("env_id", ["Pendulum-v1", "LunarLanderContinuous-v3", "Swimmer-v5"])
def test_an_open_episode_replayed_into_a_new_env_goes_on_as_the_first(env_id):
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_xddpg.study.episodes import EpisodeRecorder, continue_episodes, record_episodes

    def actions(rng, n):
        return [rng.uniform(-1, 1, size=(2, *first.action_space.shape)).astype(np.float32) for _ in range(n)]

    first = make_vec_env(env_id, n_envs=2, seed=3, wrapper_class=EpisodeRecorder)
    first.reset()
    rng = np.random.default_rng(0)
    for action in actions(rng, 30):  # LunarLander's episodes may end within these: a new one is recorded
        obs, *_ = first.step(action)
    records = record_episodes(first)
    assert records is not None and all(0 < len(r.actions) <= 30 for r in records)
    second = make_vec_env(env_id, n_envs=2, seed=99, wrapper_class=EpisodeRecorder)
    loaded = loaded_with(obs, second)
    assert continue_episodes(loaded, records)
    np.testing.assert_array_equal(loaded._last_obs, obs)
    assert second._seeds == [None, None]  # seed 99 was for new episodes, which a later reset must not begin
    for action in actions(rng, 300):  # the dynamics, the env's random draws and the next episodes' resets
        mine, my_reward, my_done, _ = second.step(action)
        theirs, their_reward, their_done, _ = first.step(action)
        np.testing.assert_array_equal(mine, theirs)
        np.testing.assert_array_equal(my_reward, their_reward)
        np.testing.assert_array_equal(my_done, their_done)


def test_episodes_that_replay_elsewhere_begin_anew_with_a_warning():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    from sb3_xddpg.study.episodes import EpisodeRecorder, continue_episodes, record_episodes

    first = make_vec_env("Pendulum-v1", n_envs=1, seed=3, wrapper_class=EpisodeRecorder)
    first.reset()
    for _ in range(5):
        obs, *_ = first.step(np.zeros((1, 1), dtype=np.float32))
    records = record_episodes(first)
    # One float away from where the replay arrives: not the same episode.
    loaded = loaded_with(
        np.nextafter(obs, np.inf), make_vec_env("Pendulum-v1", n_envs=1, seed=99, wrapper_class=EpisodeRecorder)
    )
    with pytest.warns(UserWarning, match="begins new episodes"):
        assert not continue_episodes(loaded, records)
    assert loaded._last_obs is None  # SB3 resets the envs at the next learn
    assert record_episodes(make_vec_env("Pendulum-v1", n_envs=1)) is None  # no recorder: nothing to keep
    assert record_episodes(VecNormalize(first)) is None  # a VecEnv wrapper's state is not replayed
    with pytest.raises(ValueError, match="records holds 2 episodes for 1 envs"):
        continue_episodes(loaded_with(obs, first), records * 2)


@pytest.mark.parametrize("model_class", [XDDPG])
def test_a_model_loaded_with_force_reset_false_goes_on_with_its_episodes(tmp_path, model_class):
    from sb3_xddpg.common.noise import RandomWalkActionNoise

    model = model_class("MlpPolicy", "Pendulum-v1", **tiny_kwargs(model_class))
    model.learn(350)  # Pendulum's episodes are 200 steps: the second one is open
    open_steps = model.budget.explorer_episode_steps.copy()
    assert open_steps.tolist() == [model.explorer_timesteps - 200]
    walk = model.action_noise.noises[0].base_noise
    assert isinstance(walk, RandomWalkActionNoise)
    walk._noise[:] = 0.25  # a walk under way, far from where a new episode's starts (0)
    model.save(tmp_path / "model.zip")
    loaded = model_class.load(tmp_path / "model.zip", env=model.get_env(), force_reset=False)
    saved_walk = loaded.action_noise.noises[0].base_noise._noise.copy()
    np.testing.assert_array_equal(loaded.budget.explorer_episode_steps, open_steps)
    loaded.learn(1, reset_num_timesteps=False)  # the explorers' episodes and their noise go on
    np.testing.assert_array_equal(loaded.budget.explorer_episode_steps, open_steps + 1)
    walked = loaded.action_noise.noises[0].base_noise._noise
    assert np.abs(walked - saved_walk).max() < 0.1  # one step of sigma 0.02 from where it was
    loaded.learn(4_000, reset_num_timesteps=False)  # several episodes end: each is counted at its length
    assert set(loaded.budget.explorer_episode_lengths) == {200}


def test_a_ga_without_the_step_counts_of_open_episodes_goes_on_as_it_has_none(tmp_path):
    model = GA("MlpPolicy", "Pendulum-v1", **tiny_kwargs(GA))
    model.learn(2_000)
    model.budget.explorer_episode_steps = np.zeros(0, dtype=np.int64)  # as a zip saved before the counts were
    model.save(tmp_path / "model.zip")
    loaded = GA.load(tmp_path / "model.zip", env=model.get_env(), force_reset=False)
    loaded.learn(2_000, reset_num_timesteps=False)  # the GA steps no explorer: nothing to refuse
    assert loaded.generation > model.generation


def test_a_model_without_the_step_counts_of_its_open_episodes_is_refused_when_they_go_on(tmp_path):
    model = XDDPG("MlpPolicy", "Pendulum-v1", **tiny_kwargs(XDDPG))
    model.learn(100)
    # A zip saved between 0.6.0.dev0 and the version that saves the counts holds none.
    model.budget.explorer_episode_steps = np.zeros(0, dtype=np.int64)
    model.save(tmp_path / "model.zip")
    loaded = XDDPG.load(tmp_path / "model.zip", env=model.get_env(), force_reset=False)
    with pytest.raises(
        ValueError, match="step counts of 0 open explorer episodes, its env has 1 explorers: load it with force_reset=True"
    ):
        loaded.learn(10, reset_num_timesteps=False)
    XDDPG.load(tmp_path / "model.zip", env=model.get_env()).learn(10, reset_num_timesteps=False)  # new episodes
