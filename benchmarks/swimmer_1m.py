"""
The paper's second env at CEM-RL's budget: Swimmer-v5, 1,000,000 environment steps (every step counted, the
population's included), run with the study runner into ``docs/study_swimmer_1m``. The gradient methods take the
zoo's Swimmer settings (zoo_configs/ddpg.yml: the MuJoCo defaults with gamma 0.9999, [400, 300], learning_starts
10k, batch 256, lr 1e-3, SB3's 1M buffer, one env; Gaussian noise 0.1 for DDPG)::

    python benchmarks/swimmer_1m.py run --variant DDPG --seeds 0
    python benchmarks/swimmer_1m.py run --variant GA --seeds 0 1 2
    python benchmarks/swimmer_1m.py run --variant XDDPG --seeds 0 1 2
    python benchmarks/swimmer_1m.py run --variant XTD3 --seeds 0          # and TD3: the X-TD3 issue's runs
    python benchmarks/swimmer_1m.py run --variant XDDPG_bridges --seeds 0 1 2   # with the bridges (defaults)
    python benchmarks/swimmer_1m.py run --variant XTD3_bridges --seeds 0 1 2

A run writes a checkpoint every 50k env steps (``checkpoint/`` in its folder, ignored by git): the same command
continues a stopped run from its last one. Each run writes ``curve.csv`` (10 noise-free episodes every 50k env
steps, on measurement seeds) and, when it is complete, ``final.json`` (50 episodes on fresh measurement seeds,
gradient steps, env steps, train wall and CPU time). Run it with one torch thread (the runner sets it).
"""

import argparse
import dataclasses
import json

from sb3_xddpg.study.runner import StudyConfig, run_study

OUT = "docs/study_swimmer_1m"
ENV_ID = "Swimmer-v5"
ZOO_SWIMMER = dict(
    env_id=ENV_ID,
    budget=1_000_000,
    out=OUT,
    net_arch=[400, 300],
    gamma=0.9999,
    buffer_size=1_000_000,
    learning_starts=10_000,
    batch_size=256,
    ddpg_noise=0.1,
    n_explorers=1,
    eval_freq=50_000,
    n_curve_episodes=10,
    n_distribution_episodes=50,
    checkpoint_freq=50_000,
)
# The GA's defaults of sb3-xddpg 0.6 (chosen by benchmarks/ga_search.py, docs/results.md "Tuning the GA"), written
# out so that a run records them whatever the defaults become (zoo_budget.py's 0.6 variants take them too).
GA_06 = dict(n_eval_episodes=1, n_champion_candidates=2, champion_eval_episodes=3)
GA_06_KWARGS = dict(elite_fraction=0.2, mutation_sigma=0.3, champion_budget=0.1)
# The hybrids' bridges back from the population, written out for the same reason: none (the runs made before they
# became defaults, and the search's runs without them), both (the first defaults, chosen by benchmarks/bridges.py),
# and the defaults now.
NO_BRIDGES = dict(guided_fraction=0.0, elite_pull=0.0)
BOTH_BRIDGES = dict(guided_fraction=0.5, elite_pull=0.1, guided_patience=0, pull_target="champion")
# Both, adapted to where each went wrong in their proof runs: the guided share falls to one probe row after 3
# generations without a guided elite (Swimmer), and the pull follows the champion's held-out duel with the injected
# actor, 3 held-out episodes each, instead of the injected actor's one selection episode (LunarLander).
ADAPTIVE_BRIDGES = dict(BOTH_BRIDGES, guided_patience=3, pull_target="duel")
HYBRID_06_KWARGS = {**GA_06_KWARGS, **NO_BRIDGES}
BRIDGED_KWARGS = {**GA_06_KWARGS, **BOTH_BRIDGES}
ADAPTIVE_KWARGS = {**GA_06_KWARGS, **ADAPTIVE_BRIDGES}
# variant: (algorithm, folder label, settings over ZOO_SWIMMER)
VARIANTS = {
    "DDPG": ("DDPG", ENV_ID, {}),
    "GA": ("GA", ENV_ID, dict(GA_06, algorithm_kwargs={"GA": GA_06_KWARGS})),
    "XDDPG": ("XDDPG", ENV_ID, dict(GA_06, algorithm_kwargs={"XDDPG": HYBRID_06_KWARGS})),
    # The X-TD3 issue's runs: the zoo's TD3 Swimmer entry is the same as its DDPG one, with TD3's own defaults.
    "TD3": ("TD3", ENV_ID, {}),
    "XTD3": ("XTD3", ENV_ID, dict(GA_06, algorithm_kwargs={"XTD3": HYBRID_06_KWARGS})),
    # The Gradient Bias issue's proof runs: with the bridges that became defaults, written out.
    "XDDPG_bridges": ("XDDPG", f"{ENV_ID}_bridges", dict(GA_06, algorithm_kwargs={"XDDPG": BRIDGED_KWARGS})),
    "XTD3_bridges": ("XTD3", f"{ENV_ID}_bridges", dict(GA_06, algorithm_kwargs={"XTD3": BRIDGED_KWARGS})),
    # The next bridges, at the proof's budget.
    "XDDPG_adaptive": ("XDDPG", f"{ENV_ID}_adaptive", dict(GA_06, algorithm_kwargs={"XDDPG": ADAPTIVE_KWARGS})),
    "XTD3_adaptive": ("XTD3", f"{ENV_ID}_adaptive", dict(GA_06, algorithm_kwargs={"XTD3": ADAPTIVE_KWARGS})),
}


def config(variant: str, seeds: list[int]) -> StudyConfig:
    algorithm, label, settings = VARIANTS[variant]
    return StudyConfig(**{**ZOO_SWIMMER, **settings}, seeds=seeds, algorithms=[algorithm], label=label)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("::")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("run", help="train the runs not finished yet (continuing stopped ones)")
    run.add_argument("--variant", required=True, choices=list(VARIANTS))
    run.add_argument("--seeds", type=int, nargs="+", default=[0])
    args = parser.parse_args()
    cfg = config(args.variant, args.seeds)
    print(json.dumps(dataclasses.asdict(cfg)), flush=True)
    run_study(cfg)


if __name__ == "__main__":
    main()
