"""
Where the training CPU goes (issue 52, item 1): SB3's TD3 and X-TD3 (``genetic_updates_per_step=1``: about one learner
update per env step, the population's included) on HalfCheetah-v5, one after the other in this process, for a short
budget. Both take the zoo's HalfCheetah settings (zoo_configs/td3.yml: [400, 300], batch 256, lr 1e-3, Gaussian noise
0.1, one env), with a small ``learning_starts`` for profiling; X-TD3 the package defaults otherwise (the in-process
evaluator, which ``"auto"`` picks on fewer than 4 cores, so that the process's CPU time holds the whole run), but for
``generation_freq`` 1,000, so that 25k steps hold a generation: one is expected to cost 19 episodes of 1,000 steps (10
of the population, 9 of the champion's challenge) and the final challenge keeps 4,000 steps, so a generation starts
from about 1,000 + 19,000 + 4,000 steps on (with the default 5,000, from about 28,000)::

    python benchmarks/profile_update.py                      # TD3 and XTD3, 25k env steps each
    python benchmarks/profile_update.py --ddpg               # and DDPG and XDDPG
    python benchmarks/profile_update.py --profile --top 30   # with cProfile: top functions by cumulative and own time

It prints each run's process CPU time (``time.process_time``) per 1k env steps and per 1k gradient updates, the ratio
to the SB3 algorithm, and where the CPU went (exclusive times of the timed phases: gradient updates, replay sampling,
env steps, acting, the population's evaluation, the guided offspring, the rest). Run it with one torch thread (it
sets it): the numbers are CPU seconds of this process, which a busy machine changes less than wall time, but still
changes (a gradient update took 16 to 21 ms on the 2-core machine beside two other runs): the load-adjusted ratio prices
the hybrid's updates, the same torch work in both, at the SB3 run's cost per update. A run of 25k steps takes about 8
CPU minutes there. A benchmark, not a test: nothing here asserts a time.
"""

import argparse
import cProfile
import functools
import io
import os
import pstats
import time
import warnings
from collections import defaultdict
from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import DDPG, TD3
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.noise import NormalActionNoise

from sb3_xddpg import XDDPG, XTD3
from sb3_xddpg.common.evaluation.in_process import InProcessEvaluator

ENV_ID = "HalfCheetah-v5"
# zoo_configs/td3.yml's HalfCheetah-v5 (the MuJoCo defaults), learning_starts small for profiling
ZOO = dict(
    learning_rate=1e-3,
    batch_size=256,
    buffer_size=1_000_000,
    train_freq=1,
    gradient_steps=1,
    policy_kwargs=dict(net_arch=[400, 300]),
    learning_starts=1_000,
)
HYBRID = dict(genetic_updates_per_step=1.0, evaluator="in_process")


class PhaseTimer:
    """Process CPU time of nested phases: inclusive and exclusive (less the timed phases inside) seconds and calls."""

    def __init__(self) -> None:
        self.inclusive: dict[str, float] = defaultdict(float)
        self.exclusive: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self._stack: list[list[Any]] = []  # [name, start, time of the timed phases inside]

    def wrap(self, name: str | Callable[..., str], function: Callable[..., Any]) -> Callable[..., Any]:
        """
        :param name: The phase's name, or a function of the call's arguments that gives it
        :param function: What to time
        :return: ``function``, timed under ``name``
        """

        @functools.wraps(function)
        def timed(*args: Any, **kwargs: Any) -> Any:
            phase = name(*args, **kwargs) if callable(name) else name
            self._stack.append([phase, time.process_time(), 0.0])
            try:
                return function(*args, **kwargs)
            finally:
                phase, start, inside = self._stack.pop()
                elapsed = time.process_time() - start
                self.inclusive[phase] += elapsed
                self.exclusive[phase] += elapsed - inside
                self.calls[phase] += 1
                if self._stack:
                    self._stack[-1][2] += elapsed

        return timed

    def within(self, name: str) -> bool:
        """:return: Whether a phase named ``name`` is running"""
        return any(frame[0] == name for frame in self._stack)


def make_model(algorithm: str, seed: int, generation_freq: int) -> Any:
    """
    :param algorithm: TD3, XTD3, DDPG or XDDPG
    :param seed: The model's seed
    :param generation_freq: The hybrids' ``generation_freq``
    :return: The model on HalfCheetah-v5 with the zoo's settings
    """
    noise = NormalActionNoise(np.zeros(6), np.full(6, 0.1))
    cls = {"TD3": TD3, "XTD3": XTD3, "DDPG": DDPG, "XDDPG": XDDPG}[algorithm]
    hybrid = dict(HYBRID, generation_freq=generation_freq) if algorithm.startswith("X") else {}
    return cls("MlpPolicy", ENV_ID, action_noise=noise, seed=seed, **ZOO, **hybrid)


def instrument(model: Any, timer: PhaseTimer) -> None:
    """Time the phases of ``model``'s ``learn`` (its methods replaced on the instance, the evaluator's on its class)."""

    def update_phase(*args: Any, **kwargs: Any) -> str:
        return "updates (generation burst)" if timer.within("generation") or timer.within("final challenge") else "updates"

    model.train = timer.wrap(update_phase, model.train)
    model.replay_buffer.sample = timer.wrap("replay sample", model.replay_buffer.sample)
    model.replay_buffer.add = timer.wrap("replay add", model.replay_buffer.add)
    model.env.step = timer.wrap("explorer env step", model.env.step)
    model._sample_action = timer.wrap("explorer acting", model._sample_action)
    model.dump_logs = timer.wrap("logging", model.dump_logs)
    if hasattr(model, "search"):
        model.run_scheduled_generation = timer.wrap("generation", model.run_scheduled_generation)
        model.play_final_challenge = timer.wrap("final challenge", model.play_final_challenge)
        model.search.evaluate = timer.wrap("population evaluation", model.search.evaluate)
        model.search.finish_generation = timer.wrap("selection, duel, reproduction", model.search.finish_generation)
        model.bridge.guide = timer.wrap("guided offspring", model.bridge.guide)
        model.replay_buffer.add_genetic = timer.wrap("genetic memory add", model.replay_buffer.add_genetic)


def held_out_phase(timer: PhaseTimer) -> Callable[..., str]:
    """:return: The phase of an evaluator call: the population's, or a champion challenge's held-out episodes"""

    def phase(*args: Any, **kwargs: Any) -> str:
        return "population rollouts" if timer.within("population evaluation") else "held-out rollouts"

    return phase


def run(algorithm: str, steps: int, seed: int, generation_freq: int, profile: bool, top: int) -> dict[str, Any]:
    """:return: One run's counts, CPU time and phase times; with ``profile``, its cProfile report printed"""
    th.manual_seed(seed)
    model = make_model(algorithm, seed, generation_freq)
    timer = PhaseTimer()
    instrument(model, timer)
    evaluate, dump = InProcessEvaluator._evaluate, Logger.dump
    InProcessEvaluator._evaluate = timer.wrap(held_out_phase(timer), evaluate)  # type: ignore[method-assign]
    Logger.dump = timer.wrap("logging", dump)  # type: ignore[method-assign]
    profiler = cProfile.Profile() if profile else None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            start, wall = time.process_time(), time.perf_counter()
            if profiler is not None:
                profiler.enable()
            model.learn(steps)
            if profiler is not None:
                profiler.disable()
            cpu, wall = time.process_time() - start, time.perf_counter() - wall
    finally:
        InProcessEvaluator._evaluate = evaluate  # type: ignore[method-assign]
        Logger.dump = dump  # type: ignore[method-assign]
    out = dict(
        algorithm=algorithm,
        env_steps=model.num_timesteps,
        updates=model._n_updates,
        cpu=cpu,
        wall=wall,
        timer=timer,
        explorer_steps=getattr(model, "explorer_timesteps", model.num_timesteps),
        generations=getattr(model, "generation", 0),
        eval_steps=getattr(model, "eval_timesteps", 0),
        held_out_steps=getattr(model, "held_out_timesteps", 0),
        genetic_updates=getattr(model, "genetic_updates", 0),
    )
    if profiler is not None:
        for order in ("cumulative", "tottime"):
            stream = io.StringIO()
            pstats.Stats(profiler, stream=stream).sort_stats(order).print_stats(top)
            print(f"\n## {algorithm}: top {top} by {order}\n{stream.getvalue()}", flush=True)
    model.env.close()
    return out


def per_1k(seconds: float, count: int) -> str:
    return f"{1000 * seconds / count:.2f}" if count else "-"


def update_cpu(run: dict[str, Any]) -> float:
    """:return: The CPU seconds of a run's gradient updates, replay sampling apart (exclusive times)"""
    timer: PhaseTimer = run["timer"]
    return sum(seconds for phase, seconds in timer.exclusive.items() if phase.startswith("updates"))


def report(runs: list[dict[str, Any]], baseline: dict[str, dict[str, Any]]) -> None:
    """Print the runs' CPU per 1k env steps and updates, their ratio to the SB3 algorithm, and the phases."""
    print("\n| algorithm | env steps | explorer steps | evaluation steps (held-out) | generations | updates | CPU s | wall s "
          "| CPU s / 1k steps | CPU s / 1k updates | ratio / 1k steps | ratio / 1k updates |")  # fmt: skip
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in runs:
        base = baseline.get(r["algorithm"].removeprefix("X"))
        ratios = ["", ""]
        if base is not None and base is not r:
            ratios = [
                f"{(r['cpu'] / r['env_steps']) / (base['cpu'] / base['env_steps']):.3f}",
                f"{(r['cpu'] / r['updates']) / (base['cpu'] / base['updates']):.3f}",
            ]
        cells = [
            r["algorithm"], r["env_steps"], r["explorer_steps"], f"{r['eval_steps']} ({r['held_out_steps']})",
            r["generations"], r["updates"], f"{r['cpu']:.1f}",
            f"{r['wall']:.1f}", per_1k(r["cpu"], r["env_steps"]), per_1k(r["cpu"], r["updates"]), *ratios,
        ]  # fmt: skip
        print("| " + " | ".join(str(c) for c in cells) + " |")
    pairs = [
        (r, baseline[r["algorithm"][1:]]) for r in runs if r["algorithm"].startswith("X") and r["algorithm"][1:] in baseline
    ]
    if pairs:
        print(
            "\nLoad-adjusted: the hybrid's CPU with its updates priced at the SB3 run's ms per update (the same torch "
            "work: SB3's train, its replay sampling timed apart), over the SB3 run's CPU per env step"
        )
    for r, base in pairs:
        update_ms = update_cpu(base) / base["updates"]
        priced = r["cpu"] - update_cpu(r) + update_ms * r["updates"]
        ratio = (priced / r["env_steps"]) / (base["cpu"] / base["env_steps"])
        print(f"{r['algorithm']} / {base['algorithm']}: {ratio:.3f} (updates at {1000 * update_ms:.2f} ms)")
    for r in runs:
        timer: PhaseTimer = r["timer"]
        timed = sum(timer.exclusive.values())
        print(f"\n{r['algorithm']}: exclusive CPU of each phase (the rest: SB3's loop, callbacks, counting, buffers)")
        print("| phase | calls | CPU s | share | CPU s / 1k env steps | ms / call |")
        print("|---|---:|---:|---:|---:|---:|")
        rows = sorted(timer.exclusive.items(), key=lambda item: -item[1])
        rows.append(("rest of learn", r["cpu"] - timed))
        for phase, seconds in rows:
            calls = timer.calls.get(phase, 0)
            cells = [
                phase,
                calls or "",
                f"{seconds:.2f}",
                f"{100 * seconds / r['cpu']:.1f}%",
                per_1k(seconds, r["env_steps"]),
                f"{1000 * seconds / calls:.3f}" if calls else "",
            ]
            print("| " + " | ".join(str(c) for c in cells) + " |")


def load() -> str:
    one, five, _ = os.getloadavg()
    return f"load average {one:.2f} (1 min), {five:.2f} (5 min) on {os.cpu_count()} cores"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=25_000, help="env steps of each run (learn's total_timesteps)")
    parser.add_argument(
        "--generation-freq",
        type=int,
        default=1_000,
        help="the hybrids' generation_freq (the default 5,000 needs about 28k steps for a generation of HalfCheetah's)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--ddpg", action="store_true", help="also DDPG and XDDPG")
    parser.add_argument("--only", nargs="+", choices=["TD3", "XTD3", "DDPG", "XDDPG"], help="run these only")
    parser.add_argument("--profile", action="store_true", help="run cProfile on each run and print its top functions")
    parser.add_argument("--top", type=int, default=25, help="functions printed per cProfile listing")
    args = parser.parse_args()
    th.set_num_threads(1)
    algorithms = args.only or ["TD3", "XTD3", *(["DDPG", "XDDPG"] if args.ddpg else [])]
    runs = []
    for algorithm in algorithms:
        print(f"{algorithm}: learn({args.steps}), {load()}", flush=True)
        runs.append(run(algorithm, args.steps, args.seed, args.generation_freq, args.profile, args.top))
    report(runs, {r["algorithm"]: r for r in runs if not r["algorithm"].startswith("X")})
    print(f"\n{load()}")


if __name__ == "__main__":
    main()
