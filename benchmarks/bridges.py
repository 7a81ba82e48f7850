"""
The bridges back from the population (the Gradient Bias issue's items 1, 2 and 4), searched at budgets that fit:
X-DDPG with the GA of 0.6 and, as set in ``BRIDGES``, critic-guided offspring (``guided_fraction`` 0.5, CEM-RL's
half; ``both_long`` with 1000 actor steps per guided row where the others take 100), the pull toward the elite
(``elite_pull`` 0.1, Supe-RL's soft update; ``both_elite`` toward the last generation's fittest where the others pull
toward the champion), both, and critic-screened offspring (``prescreen_candidates`` 10, PGPS's pre-screening;
``screen5`` 20 with a population of 5, which spends half the evaluation steps), beside the same X-DDPG without them;
XTD3 without bridges and with both. The budgets: LunarLanderContinuous-v3 at 100k and at 300k (``LL300``: the zoo's
settings, as benchmarks/zoo_budget.py, whose 0.6 proof runs are its runs without bridges) and Swimmer-v5 at 300k (the
zoo's Swimmer settings, as benchmarks/swimmer_1m.py). Runs go into ``docs/study_bridges`` with the study runner (a
checkpoint every 50k env steps; the same command continues a stopped run)::

    python benchmarks/bridges.py run --variant LL_guided --seeds 0 1 2
    python benchmarks/bridges.py run --variant SW_GA --seeds 0 1 2      # the GA alone, side by side
    python benchmarks/bridges.py run --variant SW_both_XTD3 --seeds 0   # XTD3, without bridges and with both
    python benchmarks/bridges.py report

``both_trial`` is published only: the runs of both by main 8b9e3af, whose pull followed only the generations' held-out
trials (see docs/results.md).

The report gives each run's deployed, agent and champion means, the deployed policy's origin, the train CPU time per 1k
env steps and its ratio to the run without bridges on the same env and seed (the issue's goal: at most 1.5), with the
halves alone at the same budget below them (the GA on Swimmer; SB3's DDPG and TD3 on LunarLander 300k); then,
for the runs whose generations.csv records them (main 9161906 on), the share of the generations' elites from each
origin and the generations in which the champion beat the injected actor (with ``elite_pull``: the pulls).
Run it with one torch thread (the runner sets it).
"""

import argparse
import dataclasses
import json
import os

from records import count_cell, cpu_per_1k, deployed, elite_shares, finished_runs, generation_origins, mean_error
from swimmer_1m import ADAPTIVE_BRIDGES, BOTH_BRIDGES, GA_06, GA_06_KWARGS, NO_BRIDGES, ZOO_SWIMMER
from zoo_budget import ZOO_DDPG

from sb3_xddpg.common.results import ORIGINS
from sb3_xddpg.study.runner import StudyConfig, run_study

OUT = "docs/study_bridges"
# Each variant's bridges over NO_BRIDGES (so a variant names all it turns on, whatever the package defaults are).
BRIDGES = {
    "none": {},
    "guided": dict(guided_fraction=0.5),
    "pull": dict(elite_pull=0.1),
    "both": BOTH_BRIDGES,
    "screen": dict(prescreen_candidates=10),
    # The settings of both, run by main 8b9e3af, whose elite_pull pulled only after a generation's held-out trial in
    # which the champion beat the injected actor (two generations in thirty or none): published, not run again.
    "both_trial": dict(guided_fraction=0.5, elite_pull=0.1),
    "screen5": dict(prescreen_candidates=20, population_size=5),
    # both, with ten times the actor steps per guided row: about 0.4 of a generation's learner updates, the most the
    # issue's CPU goal (1.5x) leaves (CEM-RL gives each guided actor as many steps as its last generation's env steps)
    "both_long": dict(BOTH_BRIDGES, guided_steps=1000),
    # both, pulling toward the last generation's fittest (re-evaluated in each generation) instead of the champion
    "both_elite": dict(BOTH_BRIDGES, pull_target="elite"),
    # both, with a guided share that follows selection and a pull that follows the held-out duel
    "adaptive": ADAPTIVE_BRIDGES,
}
BASES = {
    "LL": dict(ZOO_DDPG, out=OUT, budget=100_000, checkpoint_freq=50_000),
    "SW": dict(ZOO_SWIMMER, out=OUT, budget=300_000),
    "LL300": dict(ZOO_DDPG, out=OUT, budget=300_000, checkpoint_freq=50_000),
}
LABELS = {"LL": "LunarLanderContinuous-v3", "SW": "Swimmer-v5", "LL300": "LunarLanderContinuous-v3_300k"}
# The runs without bridges that another benchmark published with the same settings and code behaviour (XDDPG and XTD3).
PUBLISHED_NONE = {"LL300": "docs/study_300k/LunarLanderContinuous-v3_0.6"}
# The hybrid classes searched, and the bridges XTD3 is run with (its runs go into an XTD3 folder beside XDDPG's).
HYBRIDS = ("XDDPG", "XTD3")
XTD3_BRIDGES = ("none", "both")
PUBLISHED_ONLY = {"both_trial"}
# The halves alone at the same budget, side by side in the report: the GA on Swimmer 300k (run here) and SB3's DDPG
# and TD3 on LunarLander 300k (benchmarks/zoo_budget.py's runs).
ALONE = {"SW": ("GA",), "LL300": ("DDPG", "TD3")}
PUBLISHED_ALONE = {"LL300": "docs/study_300k/LunarLanderContinuous-v3"}
# variant: (env, bridges, algorithm)
VARIANTS = {
    **{
        f"{env}_{name}": (env, name, "XDDPG")
        for env in BASES
        for name in BRIDGES
        if (env, name) != ("LL300", "none") and name not in PUBLISHED_ONLY
    },
    **{
        f"{env}_{name}_XTD3": (env, name, "XTD3")
        for env in ("SW", "LL300")
        for name in XTD3_BRIDGES
        if env not in PUBLISHED_NONE or name != "none"
    },
    **{
        f"{env}_{algorithm}": (env, "alone", algorithm)
        for env in ALONE
        if env not in PUBLISHED_ALONE
        for algorithm in ALONE[env]
    },
}


def config(variant: str, seeds: list[int]) -> StudyConfig:
    env, name, algorithm = VARIANTS[variant]
    kwargs = GA_06_KWARGS if name == "alone" else {**GA_06_KWARGS, **NO_BRIDGES, **BRIDGES[name]}
    label = f"{LABELS[env]}_{name}"
    settings = dict(GA_06, algorithm_kwargs={algorithm: kwargs})
    return StudyConfig(**{**BASES[env], **settings}, seeds=seeds, algorithms=[algorithm], label=label)


def _folder(env: str, name: str, algorithm: str = "XDDPG") -> str:
    """
    :return: Where the runs of a variant are (for LL300, the published folders of its runs without bridges and of the
        halves alone)
    """
    if name == "none" and env in PUBLISHED_NONE:
        return os.path.join(PUBLISHED_NONE[env], algorithm)
    if name == "alone" and env in PUBLISHED_ALONE:
        return os.path.join(PUBLISHED_ALONE[env], algorithm)
    return os.path.join(OUT, f"{LABELS[env]}_{name}", algorithm)


def _runs(env: str, name: str, algorithm: str = "XDDPG") -> dict[int, dict]:
    return finished_runs(_folder(env, name, algorithm))


def _origins(env: str, name: str, seed: int, algorithm: str) -> list[str] | None:
    """
    :return: A run's cells of the origins table (see :func:`records.generation_origins`): its generations, the
        share of the elites from each origin, the last generation whose elites held a guided row, the generations in
        which the champion and the last generation's fittest beat the injected actor, and of the former, those in
        which the champion was below the agent's last curve point (``champion_below_agent``), the same two for the
        champion in the duel, and the offspring rows guided (blank for a run that predates those columns); None for a
        run whose generations.csv predates the origin columns
    """
    run_dir = os.path.join(_folder(env, name, algorithm), f"seed_{seed}")
    origins = generation_origins(run_dir)
    if origins is None:
        return None
    shares = [f"{100 * share:.0f}%" if share is not None else "" for share in elite_shares(origins).values()]
    n = origins["generations"]
    beaten = [f"{origins[key]} of {n}" if origins[key] is not None else "" for key in ("champion_beat", "fittest_beat")]
    last_guided = origins["last_guided_elite"]
    return [
        str(n),
        *shares,
        "" if last_guided is None else str(last_guided),
        *beaten,
        f"{origins['champion_below_agent']} of {origins['champion_beat']}",
        *(count_cell(origins, key) for key in ("duel_beat", "duel_below_agent", "guided")),
    ]


def _name(bridges: str, hybrid: str) -> str:
    """:return: The bridges column of a run: the bridges, and the class when it is not XDDPG"""
    return bridges if hybrid == "XDDPG" else f"{bridges} ({hybrid})"


def _rows(env: str, name: str, runs: dict[int, dict], baseline: dict[int, dict]) -> None:
    """Print a variant's row per seed and the mean of its deployed scores"""
    for seed, final in runs.items():
        dists = final["distributions"]
        cpu, base = cpu_per_1k(final), baseline.get(seed)
        base_cpu = cpu_per_1k(base) if base else None
        cells = [
            env,
            name,
            seed,
            f"{deployed(final):.1f}",
            f"{dists['agent']['mean']:.1f}" if "agent" in dists else "",
            f"{dists['champion']['mean']:.1f}" if "champion" in dists else "",
            final.get("champion_origin", ""),
            f"{cpu:.2f}" if cpu else "",
            f"{cpu / base_cpu:.2f}" if cpu and base_cpu else "",
        ]
        print("| " + " | ".join(str(c) for c in cells) + " |")
    if runs:
        scores = [deployed(final) for final in runs.values()]
        print(f"| {env} | {name} | mean of {len(runs)} | {mean_error(scores)} | | | | | |")


def report() -> None:
    print("| env | bridges | seed | deployed | agent | champion | deployed origin | train CPU s / 1k steps | CPU ratio |")
    print("|---|---|---:|---:|---:|---:|---|---:|---:|")
    for env in BASES:
        for hybrid in HYBRIDS:
            baseline = _runs(env, "none", hybrid)
            for name in BRIDGES:
                _rows(env, _name(name, hybrid), _runs(env, name, hybrid), baseline)
        for algorithm in ALONE.get(env, ()):
            _rows(env, f"{algorithm} alone", _runs(env, "alone", algorithm), {})
    elites = " | ".join(f"elites {o}" for o in ORIGINS)
    print(
        f"\n| env | bridges | seed | generations | {elites} | last guided elite | champion beat it | last fittest beat it "
        "| of the first, the champion below the agent's curve | champion beat it in the duel | of those, below the "
        "agent's curve | guided rows |"
    )
    print("|---|---|---:|---:|" + "---:|" * len(ORIGINS) + "---:|" * 7)
    for env in BASES:
        for hybrid in HYBRIDS:
            for name in BRIDGES:
                for seed in _runs(env, name, hybrid):
                    cells = _origins(env, name, seed, hybrid)
                    if cells is not None:
                        print(f"| {env} | {_name(name, hybrid)} | {seed} | " + " | ".join(cells) + " |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("::")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("run", help="train the runs not finished yet (continuing stopped ones)")
    run.add_argument("--variant", required=True, choices=list(VARIANTS))
    run.add_argument("--seeds", type=int, nargs="+", default=[0])
    run.add_argument("--budget", type=int, help="another budget (a smoke run; not for the report)")
    run.add_argument("--out", help="another folder (a smoke run)")
    commands.add_parser("report", help="the table (markdown)")
    args = parser.parse_args()
    if args.command == "report":
        report()
        return
    cfg = config(args.variant, args.seeds)
    changes = {key: value for key, value in (("budget", args.budget), ("out", args.out)) if value is not None}
    cfg = dataclasses.replace(cfg, **changes)
    print(json.dumps(dataclasses.asdict(cfg)), flush=True)
    run_study(cfg)


if __name__ == "__main__":
    main()
