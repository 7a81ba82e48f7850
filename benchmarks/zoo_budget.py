"""
X-DDPG against DDPG at the rl-baselines3-zoo budget: LunarLanderContinuous-v3, 300,000 environment steps, the zoo's
DDPG settings for every gradient method ([400, 300], gamma 0.98, buffer 200k, learning_starts 10k, lr 1e-3,
batch 256, one env; Gaussian noise 0.1 for DDPG), run with the study runner (resumable: a finished run is
skipped, an unfinished one continues from its last checkpoint, written every 50k env steps) into ``docs/study_300k``::

    python benchmarks/zoo_budget.py run --variant DDPG --seeds 0 1 2
    python benchmarks/zoo_budget.py run --variant XDDPG_g1 --seeds 0      # genetic_updates_per_step=1 (ERL)
    python benchmarks/zoo_budget.py run --variant XDDPG_g0 --seeds 0 1 2  # genetic_updates_per_step=0
    python benchmarks/zoo_budget.py run --variant XDDPG_g0_0.3.0 --seeds 0  # the same, run with sb3-xddpg 0.3.0
    python benchmarks/zoo_budget.py run --variant XDDPG_g0_0.4.0 --seeds 0  # ... with 0.4.0 (common random numbers)
    python benchmarks/zoo_budget.py run --variant XDDPG_0.6 --seeds 0 1 2 3 4  # the defaults of 0.6
    python benchmarks/zoo_budget.py run --variant TD3 --seeds 0                # SB3 TD3, the zoo's settings
    python benchmarks/zoo_budget.py run --variant XTD3_0.6 --seeds 0           # X-TD3 with the defaults of 0.6
    python benchmarks/zoo_budget.py run --variant XDDPG_bridges --seeds 0 1 2 3 4  # with the bridges (defaults)
    python benchmarks/zoo_budget.py run --variant XTD3_bridges --seeds 0 1
    python benchmarks/zoo_budget.py run --variant XDDPG_fed_100k --seeds 0 1  # the HalfCheetah issue's search
    python benchmarks/zoo_budget.py run --variant XDDPG_wait_g0_100k --seeds 0 1  # its share that waits
    python benchmarks/zoo_budget.py report                                # table (markdown) and figure

Each run writes ``curve.csv`` (10 noise-free episodes of the agent and, for X-DDPG, of ``model.champion`` every
10k env steps, on measurement seeds) and ``final.json`` (50 episodes of each on fresh measurement seeds, gradient
steps, env steps, wall time). Run two at a time on two cores, each with one torch thread.
"""

import argparse
import csv
import dataclasses
import glob
import json
import os

import numpy as np
from halfcheetah_300k import ALL, FED, GROWN, HORIZON, MARGIN, NO_GENETIC, SHARE  # the HalfCheetah issue's mechanisms
from records import learning_curves, save_curve_figure
from swimmer_1m import ADAPTIVE_KWARGS, BRIDGED_KWARGS, GA_06, HYBRID_06_KWARGS, NO_BRIDGES  # written out once for both envs

from sb3_xddpg.study.runner import StudyConfig, run_study

OUT = "docs/study_300k"
ENV_ID = "LunarLanderContinuous-v3"
ZOO_DDPG = dict(
    env_id=ENV_ID,
    budget=300_000,
    out=OUT,
    net_arch=[400, 300],
    gamma=0.98,
    buffer_size=200_000,
    learning_starts=10_000,
    batch_size=256,
    ddpg_noise=0.1,
    n_explorers=1,
    eval_freq=10_000,
    n_curve_episodes=10,
    n_distribution_episodes=50,
)


# The GA's constructor defaults before 0.6 (3d7c4ec), pinned for the variants run before them: a rerun of those with
# today's code would otherwise take mutation_sigma=0.3 and champion_budget=0.1 (n_eval_episodes is the study's, 5).
GA_05_KWARGS = dict(mutation_sigma=0.02, champion_budget=1.0)


def _before_bridges(label: str, rate: float, common_random_numbers: bool) -> tuple[str, str, dict]:
    """:return: An X-DDPG variant of a version before the bridges and the 0.6 GA (both pinned), as it was run"""
    settings = dict(genetic_updates_per_step=rate, common_random_numbers=common_random_numbers)
    return "XDDPG", f"{ENV_ID}_{label}", dict(settings, algorithm_kwargs={"XDDPG": {**GA_05_KWARGS, **NO_BRIDGES}})


# variant: (algorithm, folder label, settings over ZOO_DDPG). The X-DDPG variants that compare with the runs made
# before common random numbers existed (sb3-xddpg < 0.4) pin common_random_numbers=False, so that a rerun from this
# version plays as those did; XDDPG_g0_0.4.0 has 0.4's default. Every X-DDPG variant run before the bridges pins
# them off (NO_BRIDGES), and the GA's settings of before 0.6 (GA_05_KWARGS). python -m sb3_xddpg.study rerun pins the
# same from the runs' config.json (sb3_xddpg.study.rerun).
VARIANTS = {
    "DDPG": ("DDPG", ENV_ID, {}),
    "AEDDPG": ("AEDDPG", ENV_ID, {}),
    "XDDPG_g1": _before_bridges("g1", 1.0, common_random_numbers=False),
    "XDDPG_g0": _before_bridges("g0", 0.0, common_random_numbers=False),
    "XDDPG_g0.3": _before_bridges("g0.3", 0.3, common_random_numbers=False),
    # The settings of XDDPG_g0, for runs made with sb3-xddpg 0.3.0 (its generation loop and champion rule): the
    # other X-DDPG runs used the 0.2.0 code, and a folder holds the runs of one code version only.
    "XDDPG_g0_0.3.0": _before_bridges("g0_0.3.0", 0.0, common_random_numbers=False),
    # The defaults of sb3-xddpg 0.4.0: common random numbers in selection.
    "XDDPG_g0_0.4.0": _before_bridges("g0_0.4.0", 0.0, common_random_numbers=True),
    # The defaults of sb3-xddpg 0.6 (the GA's chosen by benchmarks/ga_search.py), written out so that the runs record
    # them whatever the defaults become: the tuning issue's proof runs.
    "XDDPG_0.6": ("XDDPG", f"{ENV_ID}_0.6", dict(GA_06, algorithm_kwargs={"XDDPG": HYBRID_06_KWARGS})),
    # X-TD3 against SB3's TD3 (the X-TD3 issue): the zoo's TD3 entry for this env is its DDPG one with TD3's own
    # defaults (zoo_configs/td3.yml), the GA part that of XDDPG_0.6.
    "TD3": ("TD3", ENV_ID, {}),
    "XTD3_0.6": ("XTD3", f"{ENV_ID}_0.6", dict(GA_06, algorithm_kwargs={"XTD3": HYBRID_06_KWARGS})),
    # The Gradient Bias issue's proof runs: the 0.6 GA and the bridges that became defaults (guided offspring and
    # the pull, chosen by benchmarks/bridges.py), written out.
    "XDDPG_bridges": ("XDDPG", f"{ENV_ID}_bridges", dict(GA_06, algorithm_kwargs={"XDDPG": BRIDGED_KWARGS})),
    "XTD3_bridges": ("XTD3", f"{ENV_ID}_bridges", dict(GA_06, algorithm_kwargs={"XTD3": BRIDGED_KWARGS})),
    # Its second proof: the adaptive bridges that replaced them as defaults (benchmarks/bridges.py's "adaptive").
    "XDDPG_adaptive": ("XDDPG", f"{ENV_ID}_adaptive", dict(GA_06, algorithm_kwargs={"XDDPG": ADAPTIVE_KWARGS})),
    "XTD3_adaptive": ("XTD3", f"{ENV_ID}_adaptive", dict(GA_06, algorithm_kwargs={"XTD3": ADAPTIVE_KWARGS})),
    # The HalfCheetah issue's search at 100k: today's defaults, then its mechanisms one more at a time.
    **{
        f"{algorithm}{suffix}_100k": (
            algorithm,
            f"{ENV_ID}{suffix}_100k",
            dict(GA_06, budget=100_000, algorithm_kwargs={algorithm: {**ADAPTIVE_KWARGS, **mechanisms}}),
        )
        for algorithm in ("XDDPG", "XTD3")
        for suffix, mechanisms in (
            ("", {}),
            ("_fed", FED),
            ("_share", SHARE),
            ("_margin", MARGIN),
            ("_grown", GROWN),
            ("_horizon", HORIZON),
            ("_all", ALL),
            # run at 4fb0142 or later, where a share's first generation waits for learning_starts
            ("_wait", HORIZON),
            ("_wait_g0", NO_GENETIC),
        )
    },
}
# The zoo's published DDPG score on LunarLanderContinuous (rl-baselines3-zoo benchmark table).
ZOO_PUBLISHED = "230 +- 92"


def config(variant: str, seeds: list[int]) -> StudyConfig:
    algorithm, label, settings = VARIANTS[variant]
    return StudyConfig(**{**ZOO_DDPG, **settings}, seeds=seeds, algorithms=[algorithm], label=label)


def read_csv(path: str) -> list[dict[str, str]]:
    """:return: The rows of a results CSV (``curve.csv``, ``distributions.csv``), one dict per row"""
    with open(path, newline="") as file:
        return list(csv.DictReader(file))


def load_runs() -> list[dict]:
    """:return: One row per finished run: its variant, final.json, learning curve and final population"""
    rows = []
    for variant, (algorithm, label, _) in VARIANTS.items():
        for path in sorted(glob.glob(os.path.join(OUT, label, algorithm, "seed_*", "final.json"))):
            run_dir = os.path.dirname(path)
            with open(path) as file:
                final = json.load(file)
            curve = learning_curves(run_dir)
            # The 50-episode mean of each individual of the final population (GA methods only).
            distributions = os.path.join(run_dir, "distributions.csv")
            individuals = read_csv(distributions) if os.path.exists(distributions) else []
            population = [float(row["mean"]) for row in individuals if row["kind"] == "population"]
            rows.append(dict(variant=variant, final=final, curve=curve, population=population))
    return rows


def first_reaching(curve: list[tuple[int, float]], threshold: float) -> int | None:
    """:return: The first env step count at which the curve's mean reaches ``threshold`` (None: never)"""
    return next((steps for steps, mean in curve if mean >= threshold), None)


def curve_mean(curve: list[tuple[int, float]]) -> float:
    """:return: The mean of a learning curve's points after step 0: how well a run did all along, not only at the end"""
    return float(np.mean([mean for steps, mean in curve if steps > 0]))


def _k(steps: int | None) -> str:
    return "-" if steps is None else f"{steps // 1000}k"


def report(figure: str | None) -> None:
    rows = load_runs()
    print(
        "| variant | seed | deployed (50 ep.) | agent (50 ep.) | champion (50 ep.) | champion_fitness (episodes) "
        "| GA share | held-out share | gradient steps | genetic | env steps | steps to 200 (agent / champion) "
        "| train wall (s) |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for row in rows:
        final, dists = row["final"], row["final"]["distributions"]
        agent, champion = dists.get("agent", {}), dists.get("champion")
        members = ("agent", "champion") if champion else ("agent",)
        to_200 = " / ".join(_k(first_reaching(row["curve"].get(m, []), 200.0)) for m in members)
        champion_cells = ["", ""]
        if champion:
            champion_cells = [
                f"{champion['mean']:.1f} +- {champion['std']:.1f}",
                f"{final['champion_scalar_fitness']:.1f} ({final.get('champion_fitness_episodes', '')})",
            ]
        deployed = dists.get("deployed")
        cells = [
            row["variant"],
            final["seed"],
            f"{deployed['mean']:.1f} +- {deployed['std']:.1f}" if deployed else "",
            f"{agent.get('mean', float('nan')):.1f} +- {agent.get('std', 0):.1f}",
            *champion_cells,
            f"{final['eval_steps'] / final['env_steps']:.0%}" if "eval_steps" in final else "",
            f"{final['held_out_steps'] / final['env_steps']:.1%}" if "held_out_steps" in final else "",
            final.get("gradient_steps", ""),
            final.get("genetic_gradient_steps", ""),
            final["env_steps"],
            to_200,
            f"{final['train_wall_s']:.0f}",
        ]
        print("| " + " | ".join(str(c) for c in cells) + " |")
    print(
        "\n| variant | runs | deployed mean over seeds | deployed - max(agent, champion) | agent mean over seeds "
        "| champion mean over seeds | curve mean (agent / champion) | final population: mean, individuals below 50 "
        "| gradient steps | train wall (s) |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for variant in VARIANTS:
        runs = [r for r in rows if r["variant"] == variant]
        if not runs:
            continue
        mine = [r["final"] for r in runs]
        agent = np.mean([f["distributions"]["agent"]["mean"] for f in mine])
        champions = [f["distributions"]["champion"]["mean"] for f in mine if "champion" in f["distributions"]]
        champion = f"{np.mean(champions):.1f}" if champions else ""
        members = ("agent", "champion") if champions else ("agent",)
        curve_means = " / ".join(f"{np.mean([curve_mean(r['curve'][m]) for r in runs]):.1f}" for m in members)
        populations = [r["population"] for r in runs if r["population"]]
        population = ""
        if populations:
            below = sum(int(np.sum(np.array(p) < 50)) for p in populations)
            population = f"{np.mean([np.mean(p) for p in populations]):.1f}, {below} of {sum(map(len, populations))}"
        recorded = [f["gradient_steps"] for f in mine if "gradient_steps" in f]  # runs before it was recorded: blank
        updates = f"{np.mean(recorded):,.0f}" if recorded else ""
        wall = np.mean([f["train_wall_s"] for f in mine])
        deployed, gaps = "", ""
        with_deployed = [f["distributions"] for f in mine if "deployed" in f["distributions"]]
        if with_deployed:
            deployed = f"{np.mean([d['deployed']['mean'] for d in with_deployed]):.1f}"
            if all("champion" in d for d in with_deployed):  # SB3's algorithms deploy their agent: no gap
                gap = [d["deployed"]["mean"] - max(d["agent"]["mean"], d["champion"]["mean"]) for d in with_deployed]
                gaps = f"{np.mean(gap):+.1f}"
        cells = [variant, len(mine), deployed, gaps, f"{agent:.1f}", champion, curve_means, population, updates]
        cells.append(f"{wall:,.0f}")
        print("| " + " | ".join(str(c) for c in cells) + " |")
    print(f"\nrl-baselines3-zoo's published DDPG on LunarLanderContinuous: {ZOO_PUBLISHED}")
    if figure:
        draw(rows, figure)


def draw(rows: list[dict], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    colors = {
        "DDPG": "tab:blue",
        "AEDDPG": "tab:green",
        "XDDPG_g1": "tab:red",
        "XDDPG_g0": "tab:orange",
        "XDDPG_g0.3": "tab:purple",
        "XDDPG_g0_0.3.0": "tab:brown",
        "XDDPG_g0_0.4.0": "tab:pink",
        "XDDPG_0.6": "tab:olive",
        "TD3": "tab:cyan",
        "XTD3_0.6": "tab:gray",
        "XDDPG_bridges": "black",
        "XTD3_bridges": "darkgoldenrod",
        "XDDPG_adaptive": "tab:red",
        "XTD3_adaptive": "gold",
    }
    for variant in VARIANTS:
        for member, style in (("agent", "-"), ("champion", "--")):
            curves = [r["curve"][member] for r in rows if r["variant"] == variant and member in r["curve"]]
            if not curves:
                continue
            grid = np.arange(0, 300_001, 10_000)
            values = np.array([np.interp(grid, *zip(*c, strict=True)) for c in curves])
            label = f"{variant} {member} ({len(curves)} seed{'s' if len(curves) > 1 else ''})"
            ax.plot(grid, values.mean(axis=0), style, color=colors[variant], label=label)
    ax.axhline(200, color="gray", lw=0.8, ls=":")
    ax.set_title(f"{ENV_ID}, zoo DDPG settings, mean over seeds")
    ax.legend(fontsize=7, loc="lower right")
    save_curve_figure(fig, [ax], path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("::")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("run", help="train the runs not finished yet")
    run.add_argument("--variant", required=True, choices=list(VARIANTS))
    run.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    show = commands.add_parser("report", help="table of the finished runs, and the figure")
    show.add_argument("--figure", default="docs/figures/zoo_300k_lunar.png")
    args = parser.parse_args()
    if args.command == "run":
        cfg = config(args.variant, args.seeds)
        print(json.dumps(dataclasses.asdict(cfg)))
        run_study(cfg)
    else:
        report(args.figure)


if __name__ == "__main__":
    main()
