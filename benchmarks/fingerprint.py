"""
What a fixed-seed run of each algorithm ends with, as hashes of its tensors and its counts, so that a change meant to
keep behaviour (a refactor) can be checked bit for bit on one machine: record before, compare after.

    python benchmarks/fingerprint.py --out before.json            # on the old code
    python benchmarks/fingerprint.py --compare before.json        # on the new code: prints each difference

Each case learns, saves, loads and learns on (the resume path), on Pendulum-v1 with small networks and the
in-process evaluator, so that it takes seconds; bits are compared, so both runs must be on the same machine.
"""

import argparse
import hashlib
import json
import sys
import tempfile
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from swimmer_1m import ADAPTIVE_BRIDGES, BOTH_BRIDGES, NO_BRIDGES

from sb3_xddpg import GA, XDDPG, XTD3

SMALL = dict(policy_kwargs=dict(net_arch=[16, 16]), evaluator="in_process", population_size=6, seed=3)
LEARNER = dict(population_size=4, learning_starts=100, buffer_size=20_000, batch_size=32, episodic_buffer_size=2_000)
# A learner's case with duels in most generations (champion_budget=0.5) and a guided share above one row.
DUELS = dict(LEARNER, generation_freq=400, champion_budget=0.5, population_size=8)
# The hybrids' cases recorded before the bridges were defaults pin them off (NO_BRIDGES); XDDPG_bridges has the first
# defaults' bridges written out (BOTH_BRIDGES), XDDPG_adaptive today's (ADAPTIVE_BRIDGES), and XDDPG_defaults none
# written out, so that on one commit it equals the case of that commit's defaults.
CASES: dict[str, tuple[type, dict[str, Any], int, int]] = {
    "GA": (GA, dict(SMALL), 6_000, 3_000),
    "GA_champion_every_generation": (GA, dict(SMALL, champion_budget=1.0, n_eval_episodes=2), 10_000, 5_000),
    "GA_best_in_history": (GA, dict(SMALL, champion_eval_episodes=0, common_random_numbers=False), 4_000, 2_000),
    "XDDPG": (XDDPG, dict(SMALL, **LEARNER, **NO_BRIDGES, generation_freq=400), 8_000, 4_000),
    "XDDPG_bridges": (XDDPG, dict(SMALL, **LEARNER, **BOTH_BRIDGES, generation_freq=400), 8_000, 4_000),
    # With DUELS, where the adaptive bridges differ from both.
    "XDDPG_adaptive": (XDDPG, dict(SMALL, **DUELS, **ADAPTIVE_BRIDGES), 20_000, 4_000),
    "XDDPG_defaults": (XDDPG, dict(SMALL, **DUELS), 20_000, 4_000),
    "XDDPG_bridges_duels": (XDDPG, dict(SMALL, **DUELS, **BOTH_BRIDGES), 20_000, 4_000),
    "XDDPG_updates_bounds": (
        XDDPG,
        dict(
            SMALL,
            **LEARNER,
            **NO_BRIDGES,
            generation_freq=400,
            genetic_updates_per_step=0.5,
            generation_freq_bounds=(200, 800),
        ),
        8_000,
        4_000,
    ),
    "XTD3": (XTD3, dict(SMALL, **LEARNER, **NO_BRIDGES, generation_freq=400, champion_budget=0.5), 8_000, 4_000),
    "XTD3_adaptive": (XTD3, dict(SMALL, **DUELS, **ADAPTIVE_BRIDGES), 20_000, 4_000),
    "XTD3_bridges_duels": (XTD3, dict(SMALL, **DUELS, **BOTH_BRIDGES), 20_000, 4_000),
    # The hard copy on (copy_margin=0.0: any lead in the duel), with today's bridges.
    "XDDPG_copy": (XDDPG, dict(SMALL, **DUELS, **ADAPTIVE_BRIDGES, copy_margin=0.0), 20_000, 4_000),
}


def digest(value: Any) -> str:
    """:return: A short hash of a tensor's or an array's bytes"""
    array = value.detach().cpu().numpy() if isinstance(value, th.Tensor) else np.asarray(value)
    return hashlib.sha256(np.ascontiguousarray(array).tobytes()).hexdigest()[:16]


def snapshot(model: Any) -> dict[str, Any]:
    """:return: The model's search state, counts and networks, as hashes and numbers"""
    out = {
        "num_timesteps": model.num_timesteps,
        "eval_timesteps": model.eval_timesteps,
        "held_out_timesteps": model.held_out_timesteps,
        "generation": model.generation,
        "population": digest(model.population),
        "population_fitness": digest(model.population_fitness),
        "champion_params": digest(model.champion_params),
        "champion_returns": digest(model.champion_returns),
        "champion_trial_returns": digest(model.champion_trial_returns),
        "champion_generation": model.champion_generation,
        "champion_fitness": float(model.champion_fitness),
        "rng": hashlib.sha256(json.dumps(model.ga_rng.bit_generator.state, sort_keys=True).encode()).hexdigest()[:16],
        "policy": digest(th.cat([p.detach().flatten() for p in model.policy.parameters()])),
    }
    if hasattr(model, "replay_buffer"):
        out["explorer_timesteps"] = model.explorer_timesteps
        out["n_updates"] = model._n_updates
        out["genetic_memory"] = model.replay_buffer.genetic.size() if model.replay_buffer.genetic is not None else None
    return out


def run_case(name: str) -> dict[str, Any]:
    """:return: The snapshots of one case after its first learn and after a save, load and second learn"""
    cls, kwargs, first, second = CASES[name]
    th.manual_seed(0)
    model = cls("MlpPolicy", "Pendulum-v1", **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model.learn(first)
        after_first = snapshot(model)
        with tempfile.TemporaryDirectory() as folder:
            path = Path(folder) / "model.zip"
            model.save(path)
            loaded = cls.load(path, env=model.get_env(), evaluator="in_process")
            loaded.learn(second, reset_num_timesteps=False)
    return {"first": after_first, "resumed": snapshot(loaded)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", help="write the fingerprints here (JSON)")
    parser.add_argument("--compare", help="compare with the fingerprints in this file; exit 1 on a difference")
    parser.add_argument("--cases", nargs="*", default=list(CASES), choices=list(CASES))
    args = parser.parse_args()
    th.set_num_threads(1)
    prints = {name: run_case(name) for name in args.cases}
    if args.out:
        Path(args.out).write_text(json.dumps(prints, indent=1))
    if args.compare:
        recorded = json.loads(Path(args.compare).read_text())
        compared = [name for name in prints if name in recorded]
        if len(compared) < len(prints):
            print(f"not in {args.compare}, so not compared: {', '.join(n for n in prints if n not in recorded)}")
        differences = [
            f"{name} {stage} {key}: {recorded[name][stage].get(key)} -> {value}"
            for name in compared
            for stage, values in prints[name].items()
            for key, value in values.items()
            if recorded[name][stage].get(key) != value
        ]
        print("\n".join(differences) or f"identical: {', '.join(compared)}")
        sys.exit(1 if differences else 0)
    if not args.out:
        print(json.dumps(prints, indent=1))


if __name__ == "__main__":
    main()
