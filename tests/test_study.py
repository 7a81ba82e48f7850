import json
import os

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces

# Optional dependencies (pip install sb3-xddpg[study]); CI installs them, so these tests run there.
pd = pytest.importorskip("pandas", reason="the study tests need pandas: pip install 'sb3-xddpg[study]'")
pytest.importorskip("matplotlib", reason="the study tests need matplotlib: pip install 'sb3-xddpg[study]'")

from conftest import assert_warned_at_caller
from sb3_contrib import ARS
from stable_baselines3.common.callbacks import BaseCallback

from sb3_xddpg import GA
from sb3_xddpg.common.results import ORIGINS
from sb3_xddpg.study import (
    FitnessDistributionCallback,
    StudyConfig,
    best_in_history,
    estimate_fitness_distribution,
    estimate_population_distributions,
    run_study,
)
from sb3_xddpg.study.__main__ import build_parser
from sb3_xddpg.study.plots import load_runs, write_report
from sb3_xddpg.study.records import CsvWriter
from sb3_xddpg.study.runner import make_model
from sb3_xddpg.xtd3.bridges import beaten_by_champion, beaten_by_elite, beaten_in_duel


class ConstantRewardEnv(gym.Env):
    """Same 10-step episode whatever the seed and the action: every policy has a zero-spread distribution."""

    observation_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
    action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(2, dtype=np.float32), {}

    def step(self, action):
        self.t += 1
        return np.zeros(2, dtype=np.float32), 1.0, self.t >= 10, False, {}


class NoisyRewardEnv(gym.Env):
    """One-step episodes whose return is N(3, SIGMA) drawn from the env's seeded generator, whatever the action."""

    SIGMA = 2.0
    observation_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
    action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(2, dtype=np.float32), {}

    def step(self, action):
        return np.zeros(2, dtype=np.float32), float(self.np_random.normal(3.0, self.SIGMA)), True, False, {}


def _ga(env_fn, **kwargs):
    return GA("MlpPolicy", env_fn(), population_size=4, n_eval_episodes=1, policy_kwargs=dict(net_arch=[8]), seed=0, **kwargs)


@pytest.mark.parametrize("kind", ["row", "champion_actor", "sb3_policy"])
def test_deterministic_env_gives_zero_spread(kind):
    model = _ga(ConstantRewardEnv, population_env=ConstantRewardEnv)
    if kind == "row":
        dist = estimate_fitness_distribution(model.population[1], ConstantRewardEnv, n_episodes=50, model=model)
    elif kind == "champion_actor":
        dist = estimate_fitness_distribution(model.individual(model.population[2]), ConstantRewardEnv, n_episodes=50)
    else:  # not a DDPG actor: the generic predict() rollout
        dist = estimate_fitness_distribution(ARS("LinearPolicy", ConstantRewardEnv(), seed=0), ConstantRewardEnv, 50)
    assert dist.n_episodes == 50
    np.testing.assert_array_equal(dist.returns, np.full(50, 10.0))
    assert dist.std == 0.0
    assert dist.mean == 10.0
    assert set(dist.quantiles.values()) == {10.0}
    assert dist.n_steps == 500


@pytest.mark.parametrize("generic", [False, True])
def test_known_noise_env_gives_expected_spread(generic):
    model = _ga(NoisyRewardEnv, population_env=NoisyRewardEnv)
    individual = ARS("LinearPolicy", NoisyRewardEnv(), seed=0) if generic else model.champion_params
    n = 400
    dist = estimate_fitness_distribution(individual, NoisyRewardEnv, n_episodes=n, seed=1, model=model)
    assert dist.n_episodes == n
    # The std of n normal samples has relative standard error ~ 1/sqrt(2n) (3.5% here): 5 standard errors.
    assert dist.std == pytest.approx(NoisyRewardEnv.SIGMA, rel=5 / np.sqrt(2 * n))
    assert dist.mean == pytest.approx(3.0, abs=5 * NoisyRewardEnv.SIGMA / np.sqrt(n))
    q = dist.quantiles
    assert q[0.05] < q[0.25] < q[0.5] < q[0.75] < q[0.95]
    assert dist.gap(dist.mean + 1.5) == pytest.approx(1.5)
    # Same seed, same episodes: the estimate is reproducible.
    again = estimate_fitness_distribution(individual, NoisyRewardEnv, n_episodes=n, seed=1, model=model)
    np.testing.assert_array_equal(dist.returns, again.returns)


def test_population_distributions_share_episodes():
    model = _ga(NoisyRewardEnv, population_env=NoisyRewardEnv)
    dists = estimate_population_distributions(model.population, model.population_evaluator, n_episodes=20, seed=3)
    assert len(dists) == model.population_size
    # The return does not depend on the action, and every individual plays the same seeds.
    for dist in dists[1:]:
        np.testing.assert_array_equal(dist.returns, dists[0].returns)
    assert dists[0].std > 0


def test_best_in_history_rule():
    history = [
        np.array([1.0, 3.0, 2.0]),  # first generation: its best is a record
        np.array([2.0, 3.0, 2.0]),  # ties the best so far: not a record
        np.array([5.0, np.nan, 1.0]),  # NaN is ignored
        np.array([4.0, 4.5, 0.0]),  # below the best so far
        np.array([np.inf, -1.0, 6.0]),  # inf never counts, 6 beats 5
    ]
    assert best_in_history(history) == [(0, 1), (2, 0), (4, 2)]
    assert best_in_history([np.array([np.nan, np.nan])]) == []


class _FitnessHistory(BaseCallback):
    def __init__(self):
        super().__init__()
        self.history = []

    def _on_step(self) -> bool:
        self.history.append(self.model.last_generation.fitness.copy())
        return True


def test_callback_records_best_in_history_and_last_population(tmp_path):
    model = GA("MlpPolicy", "Pendulum-v1", population_size=4, n_eval_episodes=1, policy_kwargs=dict(net_arch=[8]), seed=2)
    history = _FitnessHistory()
    path = str(tmp_path / "dist.csv")
    tracker = FitnessDistributionCallback(n_episodes=3, csv_path=path, generations_path=str(tmp_path / "gen.csv"))
    model.learn(4 * 200 * 6, callback=[tracker, history])
    expected = best_in_history(history.history)
    best = [r for r in tracker.history if r["kind"] == "best"]
    assert [(r["generation"], r["individual"]) for r in best] == expected
    for record in best:
        assert record["scalar_fitness"] == history.history[record["generation"]][record["individual"]]
        assert record["gap"] == pytest.approx(record["scalar_fitness"] - record["mean"])
    population = [r for r in tracker.history if r["kind"] == "population"]
    assert [r["individual"] for r in population] == list(range(4))
    assert {r["generation"] for r in population} == {len(history.history) - 1}
    frame = pd.read_csv(path)
    assert len(frame) == len(tracker.history)
    assert all(len(r.split()) == 3 for r in frame["returns"])
    generations = pd.read_csv(tmp_path / "gen.csv")
    np.testing.assert_allclose(generations["best_fitness"], [h.max() for h in history.history], rtol=1e-5)
    # Measurement is not training: the GA's step count holds its own evaluations only.
    assert model.num_timesteps == model.eval_timesteps


class _OriginHistory(BaseCallback):
    """Whether each generation's champion beat the injected actor, and where it and the elites come from, seen when
    the tracker before it sees the generation."""

    def __init__(self):
        super().__init__()
        self.rows = {}

    def _on_step(self) -> bool:
        self._see()
        return True

    def _on_training_end(self) -> None:
        self._see()

    def _see(self) -> None:
        result = self.model.last_generation
        if result is not None and result.generation not in self.rows:
            origins = result.origins[result.elites.numpy()]
            beaten = [int(rule(result)) for rule in (beaten_by_champion, beaten_by_elite, beaten_in_duel)]
            guided = int(np.sum(result.origins[self.model.n_elites :] == ORIGINS.index("guided")))
            self.rows[result.generation] = [*beaten, guided, ORIGINS[self.model.search.champion_origin]] + [
                int(np.sum(origins == code)) for code in range(len(ORIGINS))
            ]


def test_generation_records_say_where_the_champion_and_the_elites_come_from(tmp_path):
    from sb3_xddpg import XDDPG

    model = XDDPG(
        "MlpPolicy", "Pendulum-v1", population_size=5, elite_fraction=0.4, generation_freq=200, learning_starts=200,
        guided_fraction=0.5, guided_steps=2, batch_size=16, policy_kwargs=dict(net_arch=[8]), seed=1,
    )  # fmt: skip
    tracker = FitnessDistributionCallback(n_episodes=1, generations_path=str(tmp_path / "gen.csv"), track_best=False)
    seen = _OriginHistory()
    model.learn(6_000, callback=[tracker, seen])
    generations = pd.read_csv(tmp_path / "gen.csv")
    columns = ["injected_beaten", "injected_beaten_by_elite", "injected_beaten_in_duel", "guided", "champion_origin"]
    columns += [f"elites_{origin}" for origin in ORIGINS]
    assert list(generations["generation"]) == sorted(seen.rows) and len(seen.rows) >= 3
    assert generations[columns].values.tolist() == [seen.rows[g] for g in sorted(seen.rows)]
    assert (generations[columns[5:]].sum(axis=1) == model.n_elites).all()
    assert generations["guided"].max() == 1  # half of the 2 offspring rows (the third is the injected actor's)


def test_a_generation_the_budget_cut_records_no_elites(tmp_path):
    model = GA("MlpPolicy", "Pendulum-v1", population_size=4, n_eval_episodes=1, policy_kwargs=dict(net_arch=[8]), seed=2)
    model.learn(4 * 200 * 2)
    tracker = FitnessDistributionCallback(n_episodes=1, generations_path=str(tmp_path / "gen.csv"), track_best=False)
    tracker.init_callback(model)
    tracker._on_training_start()
    assert model.run_generation(max_steps=300).cut_by_budget  # its episodes truncated to fit 300 steps
    tracker._check_generation()
    (row,) = pd.read_csv(tmp_path / "gen.csv").to_dict("records")
    assert all(np.isnan(row[f"elites_{origin}"]) for origin in ORIGINS)
    assert row["champion_origin"] in ORIGINS


def test_a_results_csv_continued_keeps_the_header_it_was_begun_with(tmp_path):
    path = str(tmp_path / "gen.csv")
    CsvWriter(path, ["generation", "best_fitness"]).write(dict(generation=0, best_fitness=1.5))
    with pytest.warns(UserWarning, match=r"begun without the columns \['champion_origin'\]") as record:
        writer = CsvWriter(path, ["generation", "champion_origin", "best_fitness"])
    assert_warned_at_caller(record, "begun without the columns")
    writer.write(dict(generation=1, champion_origin="guided", best_fitness=2.5))
    assert pd.read_csv(path).values.tolist() == [[0, 1.5], [1, 2.5]]  # one table, in its own columns
    with pytest.raises(ValueError, match=r"columns this version does not write: \['best_fitness'\]"):
        CsvWriter(path, ["generation"])
    # A file with a header and no row yet (a checkpoint before the first row) takes this version's header.
    empty = str(tmp_path / "empty.csv")
    CsvWriter(empty, ["generation"])
    CsvWriter(empty, ["generation", "champion_origin"]).write(dict(generation=0, champion_origin="injected"))
    assert pd.read_csv(empty).values.tolist() == [[0, "injected"]]


@pytest.mark.slow
def test_study_smoke(tmp_path):
    th.set_num_threads(1)
    budget = 2_600
    config = StudyConfig(
        env_id="Pendulum-v1",
        budget=budget,
        seeds=[0],
        out=str(tmp_path / "results"),
        net_arch=[16, 16],
        population_size=4,
        n_eval_episodes=1,
        n_champion_candidates=1,
        champion_eval_episodes=1,  # X-DDPG: after 400 steps a generation (1,200), 1,000 kept for the final challenge
        generation_freq=400,
        n_explorers=2,
        learning_starts=1_200,  # few gradient steps: the test checks the plumbing, not the learning
        batch_size=16,
        buffer_size=5_000,
        ars_n_delta=2,
        eval_freq=800,
        n_curve_episodes=2,
        n_distribution_episodes=6,
        verbose=0,
    )
    finals = run_study(config)
    assert {f["algorithm"] for f in finals} == {"GA", "XDDPG", "AEDDPG", "DDPG", "ARS"}
    paths = write_report(config.out)
    for name in ("fig1", "fig2", "fig3", "fig4a", "fig4b"):
        assert os.path.getsize(paths[name]) > 10_000, name

    # Every table row comes from a run's final.json.
    with open(paths["table"]) as file:
        rows = [line.split("|")[1:-1] for line in file.read().splitlines()[2:]]
    table = {(r[1].strip(), r[2].strip()): [c.strip() for c in r] for r in rows}
    assert set(table) == {
        ("GA", "champion"),
        ("GA", "deployed"),
        ("GA", "population_best"),
        ("XDDPG", "agent"),
        ("XDDPG", "champion"),
        ("XDDPG", "deployed"),
        ("XDDPG", "population_best"),
        ("AEDDPG", "agent"),
        ("AEDDPG", "deployed"),
        ("DDPG", "agent"),
        ("DDPG", "deployed"),
        ("ARS", "agent"),
        ("ARS", "deployed"),
    }
    for final in finals:
        for member, dist in final["distributions"].items():
            row = table[(final["algorithm"], member)]
            assert int(row[8]) == final["env_steps"]
            assert row[4] == f"{dist['mean']:.1f} +- 0.0"
            assert dist["n_episodes"] == len(dist["returns"]) == 6
        if final["algorithm"] == "ARS":  # sb3-contrib's ARS runs whole rollouts past its budget
            assert final["env_steps"] >= budget
        else:  # the budget rule: every algorithm spends its budget (within 5%), none passes it
            assert 0.95 * budget <= final["env_steps"] <= budget
    assert int(table[("DDPG", "agent")][8]) == budget
    assert int(table[("AEDDPG", "agent")][8]) == budget

    data = load_runs(config.out)
    dist = data["distributions"]
    assert set(dist["algorithm"]) == {"GA", "XDDPG"}
    assert all(len(r.split()) == 6 for r in dist["returns"])
    assert (dist["n_episodes"] == 6).all()
    # The best-in-history gap in the table is the mean of the GA's recorded gaps.
    ga_best = dist[(dist["algorithm"] == "GA") & (dist["kind"] == "best")]
    assert table[("GA", "champion")][6] == f"{ga_best['gap'].mean():+.1f} ({len(ga_best)})"
    curves = data["curves"]
    assert set(zip(curves["algorithm"], curves["member"], strict=True)) == {k for k in table if k[1] in ("agent", "champion")}
    assert curves.groupby(["algorithm", "member"])["timesteps"].max().min() >= 0.95 * budget  # a last point at the end

    # Completed runs are skipped when the same study runs again (resume).
    final_path = os.path.join(config.run_dir("DDPG", 0), "final.json")
    with open(final_path) as file:
        before = json.load(file)
    assert run_study(config) == []
    with open(final_path) as file:
        assert json.load(file) == before


@pytest.mark.parametrize(
    "flag, expected",
    [
        ([], {"GA": True, "XDDPG": False}),
        (["--common-random-numbers"], {"GA": True, "XDDPG": True}),
        (["--no-common-random-numbers"], {"GA": False, "XDDPG": False}),
    ],
)
def test_study_common_random_numbers_default_to_each_algorithms_own(flag, expected):
    args = build_parser().parse_args(["run", "--env", "Pendulum-v1", "--budget", "1", "--seeds", "0", *flag])
    config = StudyConfig(
        env_id="Pendulum-v1",
        budget=1,
        seeds=[0],
        common_random_numbers=args.common_random_numbers,
        net_arch=[8],
        population_size=4,
        n_explorers=1,
    )
    for algorithm, value in expected.items():
        assert make_model(config, algorithm, seed=0).common_random_numbers is value


def test_study_runs_the_td3_versions_when_asked_for(tmp_path):
    from stable_baselines3 import TD3
    from stable_baselines3.common.noise import NormalActionNoise

    from sb3_xddpg import AETD3, XTD3
    from sb3_xddpg.study import PAPER_ALGORITHMS

    assert StudyConfig(env_id="Pendulum-v1", budget=1, seeds=[0]).algorithms == list(PAPER_ALGORITHMS)
    config = StudyConfig(
        env_id="Pendulum-v1",
        budget=1_600,
        seeds=[0],
        algorithms=["XTD3"],
        out=str(tmp_path / "results"),
        net_arch=[8],
        population_size=4,
        n_eval_episodes=1,
        n_champion_candidates=1,
        champion_eval_episodes=1,
        generation_freq=200,
        n_explorers=2,
        learning_starts=1_400,
        batch_size=16,
        buffer_size=2_000,
        eval_freq=10_000,
        n_curve_episodes=1,
        n_distribution_episodes=2,
        checkpoint_freq=0,
        verbose=0,
    )
    # Each as its DDPG counterpart: the hybrid's population settings and explorers, the explorers, SB3's noise.
    for algorithm, model_class, n_envs in (("XTD3", XTD3, 2), ("AETD3", AETD3, 2), ("TD3", TD3, 1)):
        model = make_model(config, algorithm, seed=0)
        assert type(model) is model_class and model.n_envs == n_envs and model.policy_delay == 2
    assert make_model(config, "XTD3", seed=0).population_size == 4
    assert isinstance(make_model(config, "TD3", seed=0).action_noise, NormalActionNoise)
    (final,) = run_study(config)
    assert final["algorithm"] == "XTD3" and final["generations"] >= 1 and {"agent", "deployed"} <= set(final["distributions"])
    # The population's records, as for X-DDPG.
    assert os.path.getsize(os.path.join(config.run_dir("XTD3", 0), "generations.csv")) > 0


@pytest.mark.parametrize("sizes", [["0"], ["64", "-1"]])
def test_study_command_refuses_a_non_positive_layer_size(sizes, capsys):
    with pytest.raises(SystemExit) as exit_:
        build_parser().parse_args(["run", "--env", "Pendulum-v1", "--budget", "1", "--net-arch", *sizes])
    assert exit_.value.code == 2
    error = capsys.readouterr().err
    assert "argument --net-arch: a hidden layer size must be a positive integer" in error and repr(sizes[-1]) in error


@pytest.mark.parametrize(
    "net_arch, message",
    [([0], r"net_arch\[0\] .* must be an integer >= 1, got 0"), ([64, -1], r"net_arch\[1\]"), (64, "net_arch must be a list")],
)
def test_study_config_refuses_a_non_positive_layer_size(net_arch, message):
    with pytest.raises(ValueError, match=message):
        StudyConfig(env_id="Pendulum-v1", budget=1, seeds=[0], net_arch=net_arch)


@pytest.mark.parametrize(
    "arguments, flag",
    [
        (["--env", "Pendulum-v1", "--budget", "100", "--seeds", "-3"], "argument --seeds: a seed must be an integer in"),
        (["--env", "Pendulum-v1", "--budget", "100", "--seeds", "4294967296"], "argument --seeds"),
        (["--env", "CartPole-v1", "--budget", "100", "--seeds", "0"], "--env 'CartPole-v1' has the action space Discrete(2)"),
        (["--env", "NoSuchEnv-v0", "--budget", "100", "--seeds", "0"], "--env 'NoSuchEnv-v0' is not an env"),
        (["--env", "Pendulum-v1", "--budget", "0", "--seeds", "0"], "argument --budget: the budget must be a positive"),
        (["--env", "Pendulum-v1", "--budget", "100", "--algorithm-kwargs", "[1]"], "argument --algorithm-kwargs"),
    ],
)
def test_study_run_refuses_bad_arguments_before_writing_anything(arguments, flag, tmp_path, capsys):
    from sb3_xddpg.study.__main__ import main

    out = tmp_path / "results"
    with pytest.raises(SystemExit) as exit_:
        main(["run", *arguments, "--algorithms", "GA", "--out", str(out)])
    assert exit_.value.code == 2  # argparse's status for a usage error
    error = capsys.readouterr().err
    assert flag in error and error.startswith("usage: python -m sb3_xddpg.study run")
    assert not out.exists()  # no folder, no config.json


def test_study_report_refuses_a_folder_that_does_not_exist(tmp_path, capsys):
    from sb3_xddpg.study.__main__ import main

    out = tmp_path / "missing"
    with pytest.raises(SystemExit) as exit_:
        main(["report", "--out", str(out)])
    assert exit_.value.code == 2
    assert f"--out '{out}' is not a folder" in capsys.readouterr().err
    assert not out.exists()


def test_study_run_takes_constructor_arguments_per_algorithm():
    from sb3_xddpg.study.__main__ import build_parser

    args = build_parser().parse_args(
        ["run", "--env", "Pendulum-v1", "--budget", "1", "--algorithm-kwargs", '{"XDDPG": {"mutation_sigma": 0.02}}']
    )
    assert args.algorithm_kwargs == {"XDDPG": {"mutation_sigma": 0.02}}


THIRTY_K = os.path.join(os.path.dirname(__file__), os.pardir, "docs", "study_data", "LunarLanderContinuous-v3")


def test_rerun_of_a_published_run_pins_the_defaults_changed_since():
    from sb3_xddpg.study.rerun import rerun_config

    # The 30k study (0.1.0): one gradient step per VecEnv step, mutation 0.02, a champion challenged every generation
    # by its best scalar fitness, no shared start states and no bridges, whatever today's defaults.
    config = rerun_config(os.path.join(THIRTY_K, "XDDPG", "seed_3", "config.json"), out="again", as_of="0.1.0")
    assert config.algorithm_kwargs == {
        "XDDPG": dict(
            gradient_steps=1,
            common_random_numbers=False,
            mutation_sigma=0.02,
            champion_budget=1.0,
            guided_fraction=0.0,
            elite_pull=0.0,
            guided_patience=0,
            pull_target="champion",
        )
    }
    assert (config.champion_eval_episodes, config.seeds, config.algorithms, config.out) == (0, [3], ["XDDPG"], "again")
    assert (config.n_eval_episodes, config.generation_freq, config.net_arch, config.batch_size) == (5, 2000, [64, 64], 64)
    model = make_model(config, "XDDPG", seed=3)
    assert (model.gradient_steps, model.mutation_sigma, model.guided_fraction, model.elite_pull) == (1, 0.02, 0.0, 0.0)
    # DDPG's defaults have not changed: nothing to pin. A later stage pins less: at 0.5.0 only the 0.6 changes.
    assert rerun_config(os.path.join(THIRTY_K, "DDPG", "seed_0", "config.json"), "again", "0.1.0").algorithm_kwargs == {}
    later = rerun_config(os.path.join(THIRTY_K, "XDDPG", "seed_3", "config.json"), out="again", as_of="0.5.0")
    bridges_off = dict(guided_fraction=0.0, elite_pull=0.0, guided_patience=0, pull_target="champion")
    assert later.algorithm_kwargs["XDDPG"] == dict(mutation_sigma=0.02, champion_budget=1.0, **bridges_off)
    assert later.champion_eval_episodes == 3  # the runner's default since 0.2.0


def test_rerun_refuses_a_config_without_a_stage_and_a_setting_it_does_not_know(tmp_path, capsys):
    from sb3_xddpg.study.__main__ import main
    from sb3_xddpg.study.rerun import rerun_config

    with pytest.raises(SystemExit) as exit_:
        main(["rerun", THIRTY_K, "--out", str(tmp_path / "again")])
    assert exit_.value.code == 2 and "records no stage" in capsys.readouterr().err
    assert not (tmp_path / "again").exists()
    saved = json.load(open(os.path.join(THIRTY_K, "XDDPG", "seed_0", "config.json")))
    path = tmp_path / "config.json"
    path.write_text(json.dumps(dict(saved, mutation_sgima=0.1)))
    with pytest.raises(ValueError, match=r"settings the study does not know: \['mutation_sgima'\]"):
        rerun_config(str(path), "again", "0.1.0")


def test_a_run_records_its_stage_and_its_rerun_has_its_settings(tmp_path, capsys):
    from sb3_xddpg.study.__main__ import main
    from sb3_xddpg.study.checkpoint import RunCheckpoint
    from sb3_xddpg.study.rerun import CURRENT_STAGE, rerun_config
    from sb3_xddpg.study.runner import _start_run

    config = StudyConfig(
        env_id="Pendulum-v1",
        budget=500,
        seeds=[7],
        algorithms=["XDDPG"],
        out=str(tmp_path / "first"),
        population_size=4,
        algorithm_kwargs={"XDDPG": {"mutation_sigma": 0.05}},
    )
    _start_run(config, "XDDPG", 7, RunCheckpoint(config.run_dir("XDDPG", 7)))
    path = os.path.join(config.run_dir("XDDPG", 7), "config.json")
    assert json.load(open(path))["as_of"] == CURRENT_STAGE
    again = rerun_config(path, out=str(tmp_path / "again"))
    assert again == StudyConfig(**{**vars(config), "out": str(tmp_path / "again")})
    # The command prints what it would run, one JSON line per run.
    main(["rerun", str(tmp_path / "first"), "--out", str(tmp_path / "again"), "--dry-run"])
    printed = json.loads(capsys.readouterr().out)
    assert printed["algorithm_kwargs"] == {"XDDPG": {"mutation_sigma": 0.05}} and printed["seeds"] == [7]
    assert not (tmp_path / "again").exists()


def test_the_default_changes_end_at_todays_defaults():
    import dataclasses
    import inspect

    from sb3_xddpg.study.config import MODEL_CLASSES
    from sb3_xddpg.study.rerun import DEFAULT_CHANGES, STAGES

    latest = {}
    for change in DEFAULT_CHANGES:
        assert change.stage in STAGES[1:]
        for algorithm in change.algorithms:
            latest[algorithm, change.setting] = change
    study_defaults = {item.name: item.default for item in dataclasses.fields(StudyConfig)}
    for (algorithm, setting), change in latest.items():
        if algorithm == "study":
            today = study_defaults[setting]
        else:
            today = inspect.signature(MODEL_CLASSES[algorithm]).parameters[setting].default
        assert today == change.after, (algorithm, setting)
    assert [STAGES.index(change.stage) for change in DEFAULT_CHANGES] == sorted(STAGES.index(c.stage) for c in DEFAULT_CHANGES)
