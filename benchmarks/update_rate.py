"""
Gradient steps per generation step (the Gradient Bias issue's item 3): X-DDPG with the GA of 0.6 and
``genetic_updates_per_step`` 0, 0.5 and 1 (1 is ERL's and CEM-RL's rule: one learner update per env step overall),
at the budgets of the search: LunarLanderContinuous-v3 at 300k (the zoo's settings, as benchmarks/zoo_budget.py)
and Swimmer-v5 at 300k (the zoo's Swimmer settings, as benchmarks/swimmer_1m.py). Runs go into
``docs/study_update_rate`` with the study runner (a checkpoint every 50k env steps; the same command continues a
stopped run)::

    python benchmarks/update_rate.py run --variant LL_g1 --seeds 0 1
    python benchmarks/update_rate.py run --variant SW_g0.5 --seeds 0 1
    python benchmarks/update_rate.py report

LunarLander's ``genetic_updates_per_step=0`` runs are the 0.6 proof runs (zoo_budget.py's ``XDDPG_0.6``, seeds 0-4),
which the report reads beside these. Run it with one torch thread (the runner sets it).
"""

import argparse
import dataclasses
import glob
import json
import os

from records import mean_error
from swimmer_1m import GA_06, HYBRID_06_KWARGS, ZOO_SWIMMER
from zoo_budget import ZOO_DDPG

from sb3_xddpg.study.runner import StudyConfig, run_study

OUT = "docs/study_update_rate"
RATES = {"g0": 0.0, "g0.5": 0.5, "g1": 1.0}
BASES = {
    "LL": dict(ZOO_DDPG, out=OUT, checkpoint_freq=50_000),
    "SW": dict(ZOO_SWIMMER, out=OUT, budget=300_000),
}
# variant: (settings over the env's base, folder label). LL_g0 is the published proof run folder.
VARIANTS = {
    f"{env}_{name}": (
        dict(GA_06, genetic_updates_per_step=rate, algorithm_kwargs={"XDDPG": HYBRID_06_KWARGS}),
        f"{BASES[env]['env_id']}_{name}",
    )
    for env in BASES
    for name, rate in RATES.items()
    if (env, name) != ("LL", "g0")
}
PUBLISHED_G0 = {"LL": "docs/study_300k/LunarLanderContinuous-v3_0.6/XDDPG"}


def config(variant: str, seeds: list[int]) -> StudyConfig:
    settings, label = VARIANTS[variant]
    base = BASES[variant.split("_")[0]]
    return StudyConfig(**{**base, **settings}, seeds=seeds, algorithms=["XDDPG"], label=label)


def _runs(folder: str) -> list[dict]:
    runs = []
    for path in sorted(glob.glob(os.path.join(folder, "seed_*", "final.json"))):
        with open(path) as file:
            runs.append(json.load(file))
    return runs


def report() -> None:
    print("| env | genetic_updates_per_step | seed | deployed | agent | champion | gradient steps | train CPU s / 1k steps |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for env in BASES:
        for name, rate in RATES.items():
            folder = PUBLISHED_G0.get(env) if name == "g0" else None
            folder = folder or os.path.join(OUT, f"{BASES[env]['env_id']}_{name}", "XDDPG")
            runs = _runs(folder)
            for final in runs:
                dists = final["distributions"]
                cpu = final.get("train_cpu_s")
                cells = [
                    env,
                    rate,
                    final["seed"],
                    f"{dists['deployed']['mean']:.1f}",
                    f"{dists['agent']['mean']:.1f}",
                    f"{dists['champion']['mean']:.1f}" if "champion" in dists else "",
                    final.get("gradient_steps", ""),
                    f"{1000 * cpu / final['env_steps']:.2f}" if cpu else "",
                ]
                print("| " + " | ".join(str(c) for c in cells) + " |")
            if runs:
                deployed = [f["distributions"]["deployed"]["mean"] for f in runs]
                print(f"| {env} | {rate} | mean of {len(runs)} | {mean_error(deployed)} | | | | |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("::")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("run", help="train the runs not finished yet (continuing stopped ones)")
    run.add_argument("--variant", required=True, choices=list(VARIANTS))
    run.add_argument("--seeds", type=int, nargs="+", default=[0])
    commands.add_parser("report", help="the table (markdown)")
    args = parser.parse_args()
    if args.command == "report":
        report()
        return
    cfg = config(args.variant, args.seeds)
    print(json.dumps(dataclasses.asdict(cfg)), flush=True)
    run_study(cfg)


if __name__ == "__main__":
    main()
