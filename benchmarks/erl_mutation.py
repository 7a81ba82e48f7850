"""
ERL's weight-scaled mutation against the package's Gaussian one, the GA alone, side by side on the same code and
seeds (the tuning issue's "a mutation scaled to each weight's magnitude, as ERL's is, if it measures better").

Each trial is :func:`ga_search.run_trial` (``[400, 300]`` actors, every env step counted, the champion scored on
20 fresh episodes) with the package's defaults; the ``erl<sigma>`` variants replace the GA's mutation operator for
the run by ERL's (Khadka & Tumer 2018, ``mutate_inplace``): each gene, with probability ``mutation_rate``, gets a
super mutation ``N(0, (10 |w|)^2)`` (5% of the mutated genes), a reset to ``N(0, 1)`` (5%), or ``N(0, (sigma
|w|)^2)`` (the rest), clipped to +-1e6. ``base`` is the package's mutation. One JSON line per trial goes to
``benchmarks/results/erl_mutation.jsonl``::

    python benchmarks/erl_mutation.py --variant base --seeds 0 1 2
    python benchmarks/erl_mutation.py --variant erl0.3 --seeds 0 1 2
    python benchmarks/erl_mutation.py --variant erl0.3 --seeds 0 1 2 --env LunarLanderContinuous-v3 --budget 300000
"""

import argparse
import json
import os

import numpy as np
import torch as th
from ga_search import run_trial

import sb3_xddpg.common.genetic as genetic

RESULTS = os.path.join(os.path.dirname(__file__), "results", "erl_mutation.jsonl")


def erl_mutation(params: th.Tensor, sigma: float, rate: float, rng: np.random.Generator) -> th.Tensor:
    """ERL's mutation with the signature of :func:`~sb3_xddpg.common.genetic.gaussian_mutation` (see above)."""
    if sigma == 0.0 or rate == 0.0:
        return params.clone()
    shape = tuple(params.shape)
    weights = params.numpy().astype(np.float32)
    mutated = rng.random(shape, dtype=np.float32) < rate
    kind = rng.random(shape, dtype=np.float32)
    noise = rng.standard_normal(shape, dtype=np.float32)
    scaled = weights + np.where(kind < 0.05, 10.0, sigma) * np.abs(weights) * noise
    reset = (kind >= 0.05) & (kind < 0.10)
    out = np.where(mutated & reset, noise, np.where(mutated, scaled, weights))
    return th.as_tensor(np.clip(out, -1e6, 1e6), dtype=params.dtype)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--variant", required=True, help="base, or erl<sigma> (erl0.3: ERL's mutation, sigma 0.3)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--env", default="Swimmer-v5")
    parser.add_argument("--budget", type=int, default=1_000_000)
    args = parser.parse_args()
    settings = {}
    if args.variant != "base":
        genetic.gaussian_mutation = erl_mutation  # reproduce() looks the operator up in its module
        settings = dict(mutation_sigma=float(args.variant.removeprefix("erl")))
    th.set_num_threads(1)
    for seed in args.seeds:
        result = dict(run_trial(args.env, args.budget, seed, settings), variant=args.variant)
        print(json.dumps(result), flush=True)
        with open(RESULTS, "a") as file:
            file.write(json.dumps(result) + "\n")


if __name__ == "__main__":
    main()
