"""
Where X-DDPG's steps go: a fixed interval between generations (``generation_freq``) against one that follows the
learner (``generation_freq_bounds``: doubled after a generation in which the injected DDPG actor ranks among the
elites, halved after one in which it does not), on the paper's two envs at 300,000 environment steps, with the
zoo's DDPG settings for the learner (as benchmarks/zoo_budget.py and benchmarks/swimmer_1m.py) and the same GA
settings for both variants (``GA_SETTINGS``)::

    python benchmarks/allocation.py run --env Swimmer-v5 --variant follow --seeds 0
    python benchmarks/allocation.py run --env LunarLanderContinuous-v3 --variant fixed --seeds 0
    python benchmarks/allocation.py report

Runs go to ``docs/study_allocation/<env>/<variant>/XDDPG/seed_<seed>`` through the study runner (checkpointed
every 50k steps; the same command continues a stopped run). ``report`` prints, per env and variant, the deployed
policy, the agent and the champion (50 episodes each, mean +- std), the GA's share of the env steps, gradient
steps and wall time, beside the GA alone at the same budget when benchmarks/ga_search.py has it.
"""

import argparse
import dataclasses
import glob
import json
import os

from swimmer_1m import NO_BRIDGES

from sb3_xddpg.study.runner import StudyConfig, run_study

OUT = "docs/study_allocation"
BUDGET = 300_000
# The zoo's DDPG settings per env (rl-baselines3-zoo hyperparams/ddpg.yml; zoo_configs/ddpg.yml).
ZOO = {
    "LunarLanderContinuous-v3": dict(gamma=0.98, buffer_size=200_000, eval_freq=10_000),
    "Swimmer-v5": dict(gamma=0.9999, buffer_size=1_000_000, eval_freq=50_000),
}
COMMON = dict(
    budget=BUDGET,
    out=OUT,
    net_arch=[400, 300],
    learning_starts=10_000,
    batch_size=256,
    n_explorers=1,
    n_curve_episodes=10,
    n_distribution_episodes=50,
    checkpoint_freq=50_000,
    generation_freq=5_000,
    n_eval_episodes=1,
    n_champion_candidates=2,
    champion_eval_episodes=3,
)
# The GA's settings, the same for every variant: one fitness episode, the search's best elite fraction on Swimmer
# (docs/results.md, "Tuning the GA"), a champion rule held to 10% of the evaluation steps; no bridges, as run.
GA_SETTINGS = dict(elite_fraction=0.1, mutation_sigma=0.1, champion_budget=0.1, **NO_BRIDGES)
VARIANTS = {
    "fixed": {},
    "follow": dict(generation_freq_bounds=(625, 40_000)),
}


def config(env_id: str, variant: str, seeds: list[int]) -> StudyConfig:
    xddpg = {**GA_SETTINGS, **VARIANTS[variant]}
    return StudyConfig(
        env_id=env_id,
        **{**COMMON, **ZOO[env_id]},
        seeds=seeds,
        algorithms=["XDDPG"],
        label=os.path.join(env_id, variant),
        algorithm_kwargs={"XDDPG": xddpg},
    )


def score(final: dict, member: str) -> str:
    """:return: ``mean +- std`` of a member's 50 final episodes in ``final.json``, empty if it has none"""
    summary = final["distributions"].get(member) or {}
    return f"{summary['mean']:.1f} +- {summary['std']:.1f}" if "mean" in summary else ""


def report() -> None:
    print("| env | variant | seed | deployed | agent | champion | GA share | held-out share | updates | wall (s) |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for path in sorted(glob.glob(os.path.join(OUT, "*", "*", "XDDPG", "seed_*", "final.json"))):
        parts = path.split(os.sep)
        env_id, variant, seed = parts[-5], parts[-4], parts[-2].removeprefix("seed_")
        with open(path) as file:
            final = json.load(file)

        ga_share = final["eval_steps"] / final["env_steps"]
        held_out = final.get("held_out_steps", 0) / final["env_steps"]
        print(
            f"| {env_id} | {variant} | {seed} | {score(final, 'deployed')} | {score(final, 'agent')} | "
            f"{score(final, 'champion')} | "
            f"{ga_share:.0%} | {held_out:.1%} | {final['gradient_steps']:,} | {final['train_wall_s']:.0f} |"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("::")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("run", help="train the runs not finished yet (continuing stopped ones)")
    run.add_argument("--env", required=True, choices=list(ZOO))
    run.add_argument("--variant", required=True, choices=list(VARIANTS))
    run.add_argument("--seeds", type=int, nargs="+", default=[0])
    commands.add_parser("report", help="the table of finished runs (markdown)")
    args = parser.parse_args()
    if args.command == "report":
        report()
        return
    cfg = config(args.env, args.variant, args.seeds)
    print(json.dumps(dataclasses.asdict(cfg)), flush=True)
    run_study(cfg)


if __name__ == "__main__":
    main()
