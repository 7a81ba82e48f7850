"""
Where the gradient learner is strong: HalfCheetah-v5, 300,000 environment steps (every step counted, the
population's included), run with the study runner into ``docs/study_halfcheetah_300k``. Every gradient method takes
the zoo's HalfCheetah settings (zoo_configs/td3.yml and ddpg.yml, the MuJoCo defaults: [400, 300], gamma 0.99,
SB3's 1M buffer, learning_starts 10k, batch 256, lr 1e-3, one env; Gaussian noise 0.1 for TD3 and DDPG)::

    python benchmarks/halfcheetah_300k.py run --variant TD3 --seeds 0 1 2
    python benchmarks/halfcheetah_300k.py run --variant DDPG --seeds 0 1 2
    python benchmarks/halfcheetah_300k.py report

The hybrids' search (issue 52) runs the same settings at a shorter budget, one variant of the mechanisms at a time::

    python benchmarks/halfcheetah_300k.py run --variant XTD3_fed --seeds 0 1 --budget 100000
    python benchmarks/halfcheetah_300k.py run --variant XTD3_horizon_g0 --seeds 1 --budget 100000  # learner's data
    python benchmarks/halfcheetah_300k.py run --variant XTD3_wait_g0 --seeds 1 --budget 100000  # the share waits

A run writes a checkpoint every 50k env steps (``checkpoint/`` in its folder, ignored by git): the same command
continues a stopped run from its last one. Each run writes ``curve.csv`` (10 noise-free episodes every 25k env
steps, on measurement seeds) and, when it is complete, ``final.json`` (20 episodes on fresh measurement seeds,
gradient steps, env steps, train wall and CPU time). Run it with one torch thread (the runner sets it).
"""

import argparse
import dataclasses
import json

from records import cpu_per_1k, deployed, finished_runs, mean_error

from sb3_xddpg.study.runner import StudyConfig, run_study

OUT = "docs/study_halfcheetah_300k"
ENV_ID = "HalfCheetah-v5"
ZOO_HALFCHEETAH = dict(
    env_id=ENV_ID,
    budget=300_000,
    out=OUT,
    net_arch=[400, 300],
    gamma=0.99,
    buffer_size=1_000_000,
    learning_starts=10_000,
    batch_size=256,
    ddpg_noise=0.1,
    n_explorers=1,
    eval_freq=25_000,
    n_curve_episodes=10,
    n_distribution_episodes=20,
    checkpoint_freq=50_000,
)
# The hybrids as zoo_configs/xtd3.yml and xddpg.yml have them: 4 explorers, one episode per fitness.
HYBRID = dict(n_explorers=4, n_eval_episodes=1)
# The mechanisms of the HalfCheetah issue, one more at a time: the learner fed one update per env step, the
# population's share following the winner, the pull only beyond the duel's noise, guided steps that grow.
FED = dict(genetic_updates_per_step=1.0)
SHARE = dict(FED, ga_share_bounds=[0.05, 0.5])
MARGIN = dict(SHARE, pull_margin=1.0)
GROWN = dict(MARGIN, guided_steps_per_step=0.1)
HORIZON = dict(SHARE, fitness_horizon=200)  # ERL-Re2's fitness: 200 steps, then the critic
ALL = dict(GROWN, fitness_horizon=200)
# Where the learner's data differs from TD3's, one difference removed at a time from HORIZON: no population
# transitions in its batches, no episodic memory, or one explorer at TD3's noise (settings over HYBRID).
NO_GENETIC = dict(HORIZON, genetic_fraction=0.0)
NO_EPISODIC = dict(HORIZON, episodic_fraction=0.0)
ONE_EXPLORER = dict(HYBRID, n_explorers=1)
# variant: (algorithm, settings over ZOO_HALFCHEETAH, constructor arguments)
VARIANTS: dict[str, tuple[str, dict, dict]] = {
    "TD3": ("TD3", {}, {}),
    "DDPG": ("DDPG", {}, {}),
    **{
        f"{algorithm}{suffix}": (algorithm, HYBRID, kwargs)
        for algorithm in ("XTD3", "XDDPG")
        for suffix, kwargs in (
            ("", {}),
            ("_fed", FED),
            ("_share", SHARE),
            ("_margin", MARGIN),
            ("_grown", GROWN),
            ("_horizon", HORIZON),
            ("_all", ALL),
            ("_horizon_g0", NO_GENETIC),
            ("_horizon_e0", NO_EPISODIC),
        )
    },
    **{f"{algorithm}_horizon_1x": (algorithm, ONE_EXPLORER, HORIZON) for algorithm in ("XTD3", "XDDPG")},
    # HORIZON and NO_GENETIC again, run at 4fb0142 or later, where a share's first generation waits for
    # learning_starts (a new name, so that their folders hold no runs of the schedule before)
    **{f"{algorithm}_wait": (algorithm, HYBRID, HORIZON) for algorithm in ("XTD3", "XDDPG")},
    **{f"{algorithm}_wait_g0": (algorithm, HYBRID, NO_GENETIC) for algorithm in ("XTD3", "XDDPG")},
}


def label(variant: str, budget: int) -> str:
    """:return: The run's folder under ``OUT``: the env id, with the variant and a budget other than 300k"""
    parts = (
        [ENV_ID] + ([] if variant in ("TD3", "DDPG") else [variant]) + ([] if budget == 300_000 else [f"{budget // 1000}k"])
    )
    return "_".join(parts)


def config(variant: str, seeds: list[int], budget: int = 300_000) -> StudyConfig:
    algorithm, settings, kwargs = VARIANTS[variant]
    return StudyConfig(
        **{**ZOO_HALFCHEETAH, **settings, "budget": budget}, seeds=seeds, algorithms=[algorithm],
        label=label(variant, budget), algorithm_kwargs={algorithm: kwargs} if kwargs else {},
    )  # fmt: skip


def report() -> None:
    """Print each finished run and each variant's mean over seeds, with its training CPU per 1k env steps."""
    print(
        "| variant | budget | seed | deployed (20 ep.) | agent (20 ep.) | gradient steps | env steps | train CPU (s) "
        "| CPU s / 1k |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for variant, (algorithm, _, _) in VARIANTS.items():
        for budget in (300_000, 100_000):
            runs = finished_runs(f"{OUT}/{label(variant, budget)}/{algorithm}")
            for seed, final in runs.items():
                agent = final["distributions"]["agent"]
                per_1k = cpu_per_1k(final)
                cells = [
                    variant,
                    budget,
                    seed,
                    f"{deployed(final):.1f}",
                    f"{agent['mean']:.1f} +- {agent['std']:.1f}",
                    final.get("gradient_steps", ""),
                    final["env_steps"],
                    f"{final.get('train_cpu_s', float('nan')):.0f}",
                    f"{per_1k:.1f}" if per_1k else "",
                ]
                print("| " + " | ".join(str(c) for c in cells) + " |")
            if runs:
                mean = mean_error([deployed(f) for f in runs.values()])
                print(f"| {variant} | {budget} | mean of {len(runs)} | {mean} | | | | | |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("::")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("run", help="train the runs not finished yet (continuing stopped ones)")
    run.add_argument("--variant", required=True, choices=list(VARIANTS))
    run.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    run.add_argument("--budget", type=int, default=300_000, help="env steps per run (the search: 100000)")
    commands.add_parser("report", help="table of the finished runs")
    args = parser.parse_args()
    if args.command == "run":
        cfg = config(args.variant, args.seeds, args.budget)
        print(json.dumps(dataclasses.asdict(cfg)), flush=True)
        run_study(cfg)
    else:
        report()


if __name__ == "__main__":
    main()
