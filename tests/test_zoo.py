"""rl-baselines3-zoo integration: configs, the xddpg command line (train / enjoy / tune), registration."""

import argparse
import copy
import importlib.metadata
import inspect
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

# Optional dependencies (pip install sb3-xddpg[zoo]); CI installs them, so these tests run there.
optuna = pytest.importorskip("optuna", reason="the zoo tests need optuna: pip install 'sb3-xddpg[zoo]'")
pd = pytest.importorskip("pandas", reason="the zoo tests need pandas: pip install 'sb3-xddpg[zoo]'")
pytest.importorskip("rl_zoo3", reason="the zoo tests need rl-zoo3: pip install 'sb3-xddpg[zoo]'")

import rl_zoo3.enjoy
import rl_zoo3.exp_manager
import rl_zoo3.hyperparams_opt
import rl_zoo3.train
import rl_zoo3.utils
import torch as th
import yaml
from rl_zoo3.exp_manager import ExperimentManager
from stable_baselines3 import DDPG, TD3
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.td3.policies import Actor

from sb3_xddpg import AEDDPG, AETD3, GA, XDDPG, XTD3, cli, zoo
from sb3_xddpg.common.checks import PULL_TARGETS
from sb3_xddpg.common.noise import ExplorerActionNoise

REQUIRED_ENVS = ["LunarLanderContinuous-v3", "Swimmer-v5", "Pendulum-v1", "HalfCheetah-v5", "Hopper-v5"]
CONFIG_FILES = sorted(zoo.CONFIG_DIR.glob("*.yml"))
CONFIG_CLASSES = {"xddpg": XDDPG, "aeddpg": AEDDPG, "xtd3": XTD3, "aetd3": AETD3, "ga": zoo.ZooGA, "ddpg": DDPG, "td3": TD3}
# Each config's learner part is the zoo's tuned entry of this algorithm, for the same env (its -v4 ids for -v5).
ZOO_LEARNER = {"xddpg": "ddpg", "aeddpg": "ddpg", "ddpg": "ddpg", "xtd3": "td3", "aetd3": "td3", "td3": "td3"}
# Small enough for a few seconds of training on 2 loaded cores; -params overrides the config's values.
TINY = ["policy_kwargs:dict(net_arch=[16, 16])", "learning_starts:300", "batch_size:32", "buffer_size:5000"]
# No held-out champion episodes: a generation costs exactly 4 x 1 x 200 steps, which the step counts below rely on.
TINY_GA = ["population_size:4", "n_eval_episodes:1", "tournament_size:2", "champion_eval_episodes:0"]
TINY_XDDPG = [*TINY, *TINY_GA, "generation_freq:300", "episodic_buffer_size:2000"]


def run_cli(*argv: str) -> None:
    cli.main([str(arg) for arg in argv])


def run_dir(log_folder: Path, algo: str, run: int = 1) -> Path:
    return log_folder / algo / f"Pendulum-v1_{run}"


def mean_rewards(output: str) -> list[float]:
    """:return: The "Mean reward: m +/- s" values the zoo's enjoy printed."""
    return [float(line.split()[2]) for line in output.splitlines() if line.startswith("Mean reward:")]


def test_register_is_idempotent_and_reaches_every_table():
    before = dict(rl_zoo3.utils.ALGOS)
    zoo.register()
    zoo.register()
    assert dict(rl_zoo3.utils.ALGOS) == before  # already registered at import: registering again changes nothing
    # rl_zoo3's modules hold the same dict objects, so all of them see the entries.
    for module in (rl_zoo3.train, rl_zoo3.exp_manager, rl_zoo3.enjoy):
        assert module.ALGOS is rl_zoo3.utils.ALGOS
    assert {name: rl_zoo3.utils.ALGOS[name] for name in ("xddpg", "aeddpg", "xtd3", "aetd3", "ga")} == zoo.ZOO_ALGOS
    assert rl_zoo3.exp_manager.HYPERPARAMS_SAMPLER["xddpg"] is zoo.sample_xddpg_params
    assert rl_zoo3.hyperparams_opt.HYPERPARAMS_CONVERTER["ga"] is zoo.convert_ga_params
    assert issubclass(zoo.ZooGA, GA)


@pytest.mark.parametrize("config_file", CONFIG_FILES, ids=lambda path: path.name)
def test_configs_name_the_envs_and_say_where_values_come_from(config_file):
    assert config_file.stem in CONFIG_CLASSES, f"{config_file.name}: no algorithm of that name"
    hyperparams = yaml.safe_load(config_file.read_text())
    assert set(REQUIRED_ENVS) <= set(hyperparams)
    lines = config_file.read_text().splitlines()
    for i, line in enumerate(lines):
        if line and not line[0].isspace() and not line.startswith("#"):
            assert lines[i - 1].startswith("#"), f"{config_file.name}: entry {line!r} has no comment on its source"
    assert {f"{name}.yml" for name in CONFIG_CLASSES} <= {path.name for path in CONFIG_FILES}


@pytest.mark.parametrize("algo", sorted(ZOO_LEARNER))
def test_configs_take_the_learner_part_from_the_zoos_tuned_entries(algo):
    ours = yaml.safe_load(zoo.config_path(algo).read_text())
    theirs = yaml.safe_load((Path(rl_zoo3.__file__).parent / "hyperparams" / f"{ZOO_LEARNER[algo]}.yml").read_text())
    for env_id, entry in ours.items():
        tuned = theirs[env_id.replace("-v5", "-v4")]
        # Ours: n_envs is the number of explorers, and gradient_steps -1 keeps one update per transition with them.
        for key, value in tuned.items():
            if key not in ("n_envs", "gradient_steps") or algo in ("ddpg", "td3"):
                assert entry.get(key) == value, f"{algo}.yml {env_id}: {key}"


@pytest.mark.parametrize("config_file", CONFIG_FILES, ids=lambda path: path.name)
def test_every_config_entry_builds_a_model(tmp_path, monkeypatch, config_file):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warnings to ./MUJOCO_LOG.TXT
    algo = config_file.stem
    hyperparams = yaml.safe_load(config_file.read_text())
    # "default" is the zoo's entry for unlisted envs: build it on one.
    env_ids = [env_id if env_id != "default" else "MountainCarContinuous-v0" for env_id in hyperparams]
    for env_id in env_ids:
        args = argparse.Namespace(env_kwargs=None)
        manager = ExperimentManager(
            args, algo, env_id, str(tmp_path), eval_freq=-1, config=str(config_file), seed=0, device="cpu", verbose=0
        )
        model, _ = manager.setup_experiment()
        entry = hyperparams.get(env_id, hyperparams.get("default"))
        assert type(model) is CONFIG_CLASSES[algo]
        assert model.n_envs == entry.get("n_envs", 1)
        for key in ("gamma", "population_size", "generation_freq", "episodic_fraction", "learning_starts"):
            if key in entry:
                assert getattr(model, key) == entry[key], f"{algo} {env_id}: {key}"
        if "noise_type" in entry:
            assert isinstance(model.action_noise, NormalActionNoise)
            assert np.allclose(model.action_noise._sigma, entry["noise_std"])
        model.env.close()


@pytest.mark.slow
def test_train_enjoy_record_and_continue(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    logs = tmp_path / "logs"
    # 2 explorers, a generation every 300 explorer steps (each costs 4 individuals x 1 episode x 200 steps).
    run_cli(
        "train", "--env", "Pendulum-v1", "-n", 1_600, "--seed", 0, "--eval-freq", 800, "--eval-episodes", 1,
        "--save-freq", 800, "--save-replay-buffer", "-f", logs, "--num-threads", 1, "-params", "n_envs:2", *TINY_XDDPG,
    )  # fmt: skip
    run = run_dir(logs, "xddpg")
    produced = ["Pendulum-v1.zip", "Pendulum-v1/config.yml", "Pendulum-v1/args.yml", "evaluations.npz", "best_model.zip"]
    for name in [*produced, "replay_buffer.pkl", "0.monitor.csv", "1.monitor.csv"]:
        assert (run / name).is_file(), name
    assert list(run.glob("rl_model_*_steps.zip")), "no checkpoint"
    # The zoo writes the used hyperparameters as an OrderedDict.
    config = dict(yaml.load((run / "Pendulum-v1/config.yml").read_text(), Loader=yaml.UnsafeLoader))
    assert config["population_size"] == 4 and config["gamma"] == 0.98  # -params over our xddpg.yml
    model = XDDPG.load(run / "Pendulum-v1.zip")
    assert model.num_timesteps >= 1_600 and model.generation >= 1 and model.n_envs == 2
    capsys.readouterr()

    enjoy = ["enjoy", "--env", "Pendulum-v1", "--no-render", "-n", 400, "--deterministic", "--num-threads", 1]
    run_cli(*enjoy)
    agent_rewards = mean_rewards(capsys.readouterr().out)
    run_cli(*enjoy, "--champion")
    champion_rewards = mean_rewards(capsys.readouterr().out)
    assert len(agent_rewards) == len(champion_rewards) == 1  # two 200-step episodes each, summarized

    # The loader the zoo calls inside enjoy: the agent, or the champion as an SB3 Actor.
    with zoo.enjoy_loader("xddpg", champion=True):
        champion = rl_zoo3.utils.ALGOS["xddpg"].load(str(run / "Pendulum-v1.zip"), seed=0)
    assert rl_zoo3.utils.ALGOS["xddpg"] is XDDPG  # restored
    assert isinstance(champion, Actor)
    assert th.equal(th.nn.utils.parameters_to_vector(champion.parameters()), model.champion_params)

    run_cli("enjoy", "--env", "Pendulum-v1", "-n", 30, "--champion", "--record", "-o", tmp_path / "videos")
    assert len(list((tmp_path / "videos").glob("*.mp4"))) == 1

    # Continue training from the saved model: population, champion and generation counter carry over. The budget
    # must cover a generation (800 steps) at the first generation point (300 explorer steps): the budget rule
    # uses the saved cost of the last generation.
    run_cli(
        "train", "--env", "Pendulum-v1", "-n", 1_500, "--seed", 1, "--eval-freq", -1, "-f", logs, "--num-threads", 1,
        "-i", run / "Pendulum-v1.zip", "-params", "n_envs:2", *TINY_XDDPG,
    )  # fmt: skip
    assert "Loading replay buffer" in capsys.readouterr().out  # all three memories, saved next to the model
    continued = XDDPG.load(run_dir(logs, "xddpg", 2) / "Pendulum-v1.zip")
    assert continued.generation > model.generation
    assert float(continued.champion_fitness) >= float(model.champion_fitness)
    assert isinstance(continued.action_noise, ExplorerActionNoise)  # the zoo's noise became the explorers' base


def test_the_td3_versions_train_and_enjoy(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    logs = tmp_path / "logs"
    run_cli(
        "train", "--algo", "xtd3", "--env", "Pendulum-v1", "-n", 1_200, "--seed", 0, "--eval-freq", -1, "-f", logs,
        "--num-threads", 1, "-params", "n_envs:1", "champion_eval_episodes:1", *TINY_XDDPG,
    )  # fmt: skip
    model = XTD3.load(run_dir(logs, "xtd3") / "Pendulum-v1.zip")
    assert model.generation >= 1 and model.policy_delay == 2 and len(model.critic.q_networks) == 2  # TD3's, from xtd3.yml
    capsys.readouterr()
    run_cli("enjoy", "--algo", "xtd3", "--env", "Pendulum-v1", "--no-render", "-n", 200, "--champion", "--num-threads", 1)
    assert len(mean_rewards(capsys.readouterr().out)) == 1


def test_ga_callbacks_count_environment_steps(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    # Each generation is 4 x 1 x 200 = 800 steps; --eval-freq 1000 must give an evaluation in steps, not generations.
    run_cli(
        "train", "--algo", "ga", "--env", "Pendulum-v1", "-n", 3_200, "--seed", 0, "--eval-freq", 1_000,
        "--eval-episodes", 1, "-f", tmp_path / "logs", "-params", "policy_kwargs:dict(net_arch=[16, 16])", *TINY_GA,
    )  # fmt: skip
    evaluations = np.load(run_dir(tmp_path / "logs", "ga") / "evaluations.npz")
    # Evaluations are due at 1000, 2000 and 3000 steps: after generations 2, 3 and 4 (1600, 2400, 3200 steps).
    assert list(evaluations["timesteps"]) == [1_600, 2_400, 3_200]
    assert GA.load(run_dir(tmp_path / "logs", "ga") / "Pendulum-v1.zip").generation == 4


def test_rl_zoo3_entry_points_after_import(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    # The README's way for rl_zoo3's own scripts: import sb3_xddpg.zoo (done above), then run them.
    argv = ["--algo", "aeddpg", "--env", "Pendulum-v1", "-n", 500, "--seed", 0, "--eval-freq", -1, "--num-threads", 1]
    conf = ["-conf", zoo.config_path("aeddpg"), "-params", "n_envs:1", *TINY, "episodic_buffer_size:2000"]
    monkeypatch.setattr(sys, "argv", ["train.py", *map(str, argv + conf)])
    rl_zoo3.train.train()
    assert (run_dir(tmp_path / "logs", "aeddpg") / "Pendulum-v1.zip").is_file()
    monkeypatch.setattr(sys, "argv", ["enjoy.py", "--algo", "aeddpg", "--env", "Pendulum-v1", "-f", "logs", "--no-render"])
    capsys.readouterr()
    rl_zoo3.enjoy.enjoy()
    assert len(mean_rewards(capsys.readouterr().out)) == 1


def test_samplers_give_valid_models_and_convert_back():
    rng = np.random.default_rng(0)
    for algo, model_class in (("xddpg", XDDPG), ("aeddpg", AEDDPG), ("xtd3", XTD3), ("aetd3", AETD3), ("ga", GA)):
        for _ in range(3):
            study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=int(rng.integers(1 << 30))))
            trial = study.ask()
            params = rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER[algo](trial, 1, 1, {"using_her_replay_buffer": False})
            if algo != "ga":
                assert {"gamma", "learning_rate", "tau", "batch_size", "policy_kwargs"} <= set(params)  # the learner's
                assert 0.0 <= params["episodic_fraction"] <= 0.25
            if algo not in ("aeddpg", "aetd3"):
                assert params["population_size"] in zoo.POPULATION_SIZES and 1 <= params["n_eval_episodes"] <= 5
                assert {"elite_fraction", "mutation_sigma", "mutation_rate"} <= set(params)
            if algo in ("xddpg", "xtd3"):
                assert params["generation_freq"] in zoo.GENERATION_FREQS and 0.0 <= params["genetic_fraction"] <= 0.5
                assert params["guided_fraction"] in zoo.GUIDED_FRACTIONS and params["guided_steps"] in zoo.GUIDED_STEPS
                assert params["elite_pull"] in zoo.ELITE_PULLS and params["pull_target"] in PULL_TARGETS
                assert params["prescreen_candidates"] in zoo.PRESCREEN_CANDIDATES and params["copy_margin"] in zoo.COPY_MARGINS
                assert params["fitness_horizon"] in zoo.FITNESS_HORIZONS
            # A copy: SB3's DDPG adds n_critics to the policy_kwargs dict it is given.
            small_buffer = {"buffer_size": 10} if algo != "ga" else {}
            model = model_class("MlpPolicy", "Pendulum-v1", **copy.deepcopy(params), **small_buffer)
            for key, value in params.items():
                if key not in ("action_noise", "policy_kwargs", "train_freq"):  # SB3 wraps these
                    assert getattr(model, key) == value, key
            # What --trial-id loads: the converter turns the stored trial params into the same arguments.
            converted = rl_zoo3.hyperparams_opt.HYPERPARAMS_CONVERTER[algo](trial.params)
            expected = {k: v for k, v in params.items() if k != "action_noise"}
            assert {k: v for k, v in converted.items() if k not in ("noise_type", "noise_std")} == expected


def test_tune_two_trials_complete_and_report(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    # No pruner: whether a median pruner stops the second trial depends on what the sampler draws, which every new
    # setting in the search space changes (test_tune_ga_reports_to_the_pruner covers the pruner).
    run_cli(
        "tune", "--env", "Pendulum-v1", "-n", 400, "--seed", 0, "--n-trials", 2, "--n-startup-trials", 1,
        "--n-evaluations", 1, "--eval-episodes", 1, "--sampler", "random", "--pruner", "none", "--no-optim-plots",
        "-f", tmp_path / "logs", "--num-threads", 1, "-params", "n_envs:1", *TINY_XDDPG, "learning_starts:350",
    )  # fmt: skip
    output = capsys.readouterr().out
    assert "Number of finished trials:  2" in output
    reports = list((tmp_path / "logs" / "xddpg").glob("report_Pendulum-v1_2-trials-400-random-none_*.csv"))
    assert len(reports) == 1
    report = pd.read_csv(reports[0])
    assert list(report["state"]) == ["COMPLETE", "COMPLETE"]
    assert np.isfinite(report["value"]).all()
    assert {"params_population_size", "params_mutation_sigma", "params_generation_freq", "params_genetic_fraction"} <= set(
        report.columns
    )


def test_tune_ga_reports_to_the_pruner(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    run_cli(
        "tune", "--algo", "ga", "--env", "Pendulum-v1", "-n", 2_000, "--seed", 0, "--n-trials", 2, "--n-startup-trials",
        1, "--n-evaluations", 2, "--eval-episodes", 1, "--sampler", "random", "--pruner", "median", "--no-optim-plots",
        "-f", tmp_path / "logs", "-params", "policy_kwargs:dict(net_arch=[16, 16])",
    )  # fmt: skip
    (study_file,) = (tmp_path / "logs" / "ga").glob("report_Pendulum-v1_2-trials-2000-random-median_*.pkl")
    study = pd.read_pickle(study_file)
    assert len(study.trials) == 2
    # The median pruner never prunes its startup trial; the second one may be pruned (the GA is not seeded).
    assert study.trials[0].state == optuna.trial.TrialState.COMPLETE and np.isfinite(study.trials[0].value)
    for trial in study.trials:
        assert trial.state in (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
        assert {"population_size", "n_eval_episodes", "elite_fraction", "mutation_sigma", "mutation_rate"} == set(trial.params)
        # The zoo's TrialEvalCallback reported to the pruner, in environment steps (not once per 1000 generations).
        assert trial.intermediate_values and np.isfinite(list(trial.intermediate_values.values())).all()
        if trial.state == optuna.trial.TrialState.COMPLETE:
            assert trial.value == trial.intermediate_values[max(trial.intermediate_values)]


def test_bad_algorithm_name_gives_the_zoos_error(capsys):
    with pytest.raises(SystemExit):
        run_cli("train", "--algo", "xdpg", "--env", "Pendulum-v1")
    assert "invalid choice: 'xdpg'" in capsys.readouterr().err


def test_bad_config_key_names_the_key(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(TypeError, match="populaton_size"):
        run_cli("train", "--env", "Pendulum-v1", "-n", 100, "--eval-freq", -1, "-params", "populaton_size:4", *TINY)


def test_env_missing_from_config_gives_the_zoos_error(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    conf = tmp_path / "only_pendulum.yml"
    conf.write_text("Pendulum-v1:\n  n_timesteps: 100\n  policy: 'MlpPolicy'\n")
    with pytest.raises(ValueError, match="Hyperparameters not found for xddpg-MountainCarContinuous-v0"):
        run_cli("train", "--env", "MountainCarContinuous-v0", "-conf", conf, "--eval-freq", -1)


def test_bad_command_line_of_ours(capsys):
    with pytest.raises(SystemExit, match=r"unknown command 'fit'; choose one of \['train', 'enjoy', 'tune'\]"):
        run_cli("fit")
    with pytest.raises(ValueError, match=r"--champion needs an algorithm with a population, one of \['xddpg', 'xtd3', 'ga'\]"):
        run_cli("enjoy", "--algo", "aeddpg", "--env", "Pendulum-v1", "--champion")


def test_zoo_arguments_defaults():
    args = cli.zoo_arguments("train", ["--env", "Pendulum-v1"])
    assert args[:2] == ["--algo", "xddpg"] and args[-2:] == ["-conf", str(zoo.config_path("xddpg"))]
    assert "-conf" not in cli.zoo_arguments("train", ["--algo", "sac"])  # the zoo's own config for its algorithms
    assert cli.zoo_arguments("train", ["--algo=ga", "-conf", "mine.yml"]) == ["--algo=ga", "-conf", "mine.yml"]
    assert cli.zoo_arguments("tune", ["--algo", "ga"])[-1] == "--optimize-hyperparameters"
    assert cli.zoo_arguments("enjoy", ["--algo", "ga"]) == ["--algo", "ga", "-f", "logs"]


def test_missing_config_dir_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setattr(zoo, "CONFIG_DIR", tmp_path / "nowhere")
    with pytest.raises(FileNotFoundError, match=r"No config for --algo aeddpg.*pass -conf FILE"):
        cli.zoo_arguments("train", ["--algo", "aeddpg"])
    assert cli.zoo_arguments("train", ["--algo", "aeddpg", "-conf", "mine.yml"])[-1] == "mine.yml"


@pytest.mark.slow
def test_module_and_console_script_run():
    # The two spellings of the command line users type: python -m sb3_xddpg, and the installed xddpg script.
    result = subprocess.run([sys.executable, "-m", "sb3_xddpg", "--help"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0 and "xddpg train [rl_zoo3 train flags]" in result.stdout
    (script,) = [entry for entry in importlib.metadata.entry_points(group="console_scripts") if entry.name == "xddpg"]
    assert script.load() is cli.main and shutil.which("xddpg") is not None


class SpaceRecorder:
    """Stands in for an optuna trial: records each space a sampler asks for and answers its first value."""

    def __init__(self):
        self.spaces = {}

    def suggest_categorical(self, name, choices):
        self.spaces[name] = ("categorical", list(choices))
        return choices[0]

    def suggest_float(self, name, low, high, log=False, step=None):
        self.spaces[name] = ("range", (low, high))
        return low

    def suggest_int(self, name, low, high, log=False, step=1):
        self.spaces[name] = ("range", (low, high))
        return low

    def set_user_attr(self, key, value):
        pass


@pytest.mark.parametrize(
    "algo, model_class", [("xddpg", XDDPG), ("xtd3", XTD3), ("ga", GA), ("aeddpg", AEDDPG), ("aetd3", AETD3)]
)
def test_tune_can_sample_every_default(algo, model_class):
    recorder = SpaceRecorder()
    rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER[algo](recorder, 1, 1, {"using_her_replay_buffer": False})
    defaults = {p.name: p.default for p in inspect.signature(model_class).parameters.values()}
    ours = [
        name for name in recorder.spaces if name in defaults and name not in ("gamma", "learning_rate", "batch_size", "tau")
    ]
    if algo != "ga":
        assert "episodic_fraction" in ours
    if algo in ("xddpg", "xtd3", "ga"):
        assert {"mutation_sigma", "mutation_rate", "population_size", "n_eval_episodes", "elite_fraction"} <= set(ours)
    for name in ours:
        kind, space = recorder.spaces[name]
        default = defaults[name]
        if kind == "categorical":
            assert default in space, (name, default, space)
        else:
            assert space[0] <= default <= space[1], (name, default, space)


def test_train_ddpg_off_the_package_envs_takes_the_zoos_hyperparameters(tmp_path, monkeypatch):
    # zoo_configs/ddpg.yml has no MountainCarContinuous-v0 entry (nor a default): rl_zoo3's own ddpg.yml has one.
    assert "-conf" not in cli.zoo_arguments("train", ["--algo", "ddpg", "--env", "MountainCarContinuous-v0"])
    assert "-conf" not in cli.zoo_arguments("tune", ["--algo=td3", "--env=MountainCarContinuous-v0"])
    assert cli.zoo_arguments("train", ["--algo", "ddpg", "--env", "Pendulum-v1"])[-1] == str(zoo.config_path("ddpg"))
    monkeypatch.chdir(tmp_path)
    run_cli(
        "train", "--algo", "ddpg", "--env", "MountainCarContinuous-v0", "-n", 300, "--seed", 0, "--eval-freq", -1,
        "-f", tmp_path / "logs", "--num-threads", 1, "-params", *TINY,
    )  # fmt: skip
    run = tmp_path / "logs" / "ddpg" / "MountainCarContinuous-v0_1"
    config = dict(yaml.load((run / "MountainCarContinuous-v0/config.yml").read_text(), Loader=yaml.UnsafeLoader))
    assert config["noise_type"] == "ornstein-uhlenbeck"  # rl_zoo3's entry for this env
    assert DDPG.load(run / "MountainCarContinuous-v0.zip").num_timesteps == 300


def test_enjoy_help_lists_our_flags_and_the_zoos(capsys):
    with pytest.raises(SystemExit) as exit_:
        run_cli("enjoy", "--help")
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert "--champion" in out and "--record" in out and "--no-render" in out  # ours, then rl_zoo3's
