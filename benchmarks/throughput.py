"""
Throughput of the population evaluation, and what the GA costs inside X-DDPG.

For LunarLanderContinuous-v3 and Swimmer-v5 it prints, in steps per second and as a ratio to the limit measured
in the same run:

- the limit: the same environments stepped with random actions in one process (no policy at all);
- the replay: the environments of the batched evaluation stepped with the actions it took, in the same lockstep
  order, with no policy: the environment cost of that very work (an env step's cost depends on the actions);
- the evaluation's forward passes alone, with no environment (same stacks, same batch shapes);
- the per-individual ``actor.predict`` loop (one individual, one episode, one step at a time);
- the reference design: one environment per individual, resetting like the limit, and one batched forward
  pass of the population per step (the project's target put it at 0.86 of the limit);
- the batched in-process evaluator (one stacked forward pass of the population per step);
- the worker-process evaluator with 1 .. ``--max-workers`` workers (efficiency = throughput / (N x in-process));
- the Ray evaluator on a local Ray cluster.

Each figure is the best of several rounds in which all measures alternate (worker pools stay up between rounds);
the single-process ones are also given per CPU-second of the process (steps / ``time.process_time()``), which
other programs on a shared machine change less.

Then, on LunarLanderContinuous-v3 with the default hyperparameters, the wall-time ratios X-DDPG / DDPG (i) at
the same explorer steps and gradient steps, (ii) at the same ``learn(total_timesteps)`` budget, (iii) per
gradient step with ``genetic_updates_per_step=1`` (as many gradient steps as DDPG for the same budget), the same
X-DDPG with ``async_generations=True``, and the peak resident memory of a default X-DDPG run.

The update cost section compares what one gradient step costs X-DDPG's learner (a minibatch mixed from the
explorer, genetic and episodic memories) and DDPG (one replay buffer), both on the same networks and batch size,
after both memories were filled by ``learn``: the two models' ``train`` alternate in rounds (ABBA order), so a
change of the machine's load falls on both alike. Unlike the end-to-end rows, its ratio holds on a busy machine.

The bridges section prices the Gradient Bias issue's bridges per generation, as a share of the CPU time of the
generation's learner updates (one per explorer step, ``generation_freq`` of them): the critic-guided offspring
(``guided_fraction=0.5``: four rows of ten take 100 actor steps each), the critic's pre-screening
(``prescreen_candidates=10``: 80 children scored on one replay batch) and the pull toward the champion, timed in
alternating rounds beside the learner's own updates, on the zoo's networks ([400, 300], batch 256).

Every process uses one torch thread (evaluation workers do too), so the figures compare like with like. The
machine load is printed before each section: on a shared machine, read the ratios, not the absolute numbers.

    python benchmarks/throughput.py           # 3 rounds, learn(30,000), memory after learn(30,000)
    python benchmarks/throughput.py --quick   # 2 rounds, learn(15,000), memory after learn(10,000)
    python benchmarks/throughput.py --skip-evaluation --skip-training --skip-memory --skip-bridges  # update cost alone
    python benchmarks/throughput.py --skip-evaluation --skip-training --skip-memory --skip-update-cost  # the bridges

(``--quick`` took 15 minutes on the quiet 2-core machine of docs/performance.md and 25 under load, most of it
gradient steps; the evaluation sections alone, without ``--quick``, about 6 minutes.)
"""

import argparse
import os
import platform
import subprocess
import sys
import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th

ENV_IDS = ("LunarLanderContinuous-v3", "Swimmer-v5")


def load() -> str:
    one, five, _ = os.getloadavg()
    return f"load average {one:.2f} (1 min), {five:.2f} (5 min) on {os.cpu_count()} cores"


def machine() -> str:
    model = "unknown CPU"
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            model = next(line.split(":", 1)[1].strip() for line in cpuinfo if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    import stable_baselines3

    from sb3_xddpg.common.evaluation.workers import ray_is_installed

    ray = "not installed"
    if ray_is_installed():
        import ray as ray_module

        ray = ray_module.__version__
    return (
        f"{model}, nproc {os.cpu_count()}, {platform.system()} {platform.release()}; python {platform.python_version()}, "
        f"torch {th.__version__}, stable-baselines3 {stable_baselines3.__version__}, gymnasium {gym.__version__}, "
        f"numpy {np.__version__}, ray {ray}"
    )


def env_factory(env_id: str):
    return lambda: gym.make(env_id)


def make_population(env_id: str, population_size: int, seed: int = 0):
    from stable_baselines3 import DDPG

    from sb3_xddpg.common.population import initial_population

    th.manual_seed(seed)
    actor = DDPG("MlpPolicy", env_id, policy_kwargs=dict(net_arch=[400, 300]), seed=seed).policy.make_actor().to("cpu")
    return actor, initial_population(actor, population_size)


class Rate:
    """Best steps/s over several measurements, by wall clock and by this process's CPU time."""

    def __init__(self) -> None:
        self.wall = 0.0
        self.cpu = 0.0

    def add(self, steps: int, wall: float, cpu: float) -> None:
        self.wall = max(self.wall, steps / wall)
        self.cpu = max(self.cpu, steps / max(cpu, 1e-9))


def timed(function, *args) -> tuple[Any, float, float]:
    """:return: What ``function`` returns (a step count, or None), its wall time and its CPU time in this process."""
    wall, cpu = time.perf_counter(), time.process_time()
    steps = function(*args)
    return steps, time.perf_counter() - wall, time.process_time() - cpu


def limit_steps(envs: list[gym.Env], seconds: float) -> int:
    """Step the environments with uniform random actions (drawn in one numpy call per step) for ``seconds``."""
    space = envs[0].action_space
    rng = np.random.default_rng(0)
    for k, env in enumerate(envs):
        env.reset(seed=k)
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        actions = rng.uniform(space.low, space.high, size=(len(envs), *space.shape)).astype(np.float32)
        for env, action in zip(envs, actions, strict=True):
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        n += len(envs)
    return n


def reference_design_steps(envs: list[gym.Env], actor, population, seconds: float) -> int:
    """
    The reference design: one environment per individual, each resetting as its episodes end (like the
    limit), and one batched forward pass of the whole population per step.
    """
    stacked = actor.stack(population)
    space = envs[0].action_space
    observations = np.array([env.reset(seed=k)[0] for k, env in enumerate(envs)], dtype=np.float32)
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        actions = actor.forward(stacked, observations[:, None])[:, 0]
        actions = space.low + 0.5 * (actions + 1.0) * (space.high - space.low)
        for k, (env, action) in enumerate(zip(envs, actions, strict=True)):
            obs, _, terminated, truncated, _ = env.step(action)
            observations[k] = env.reset()[0] if terminated or truncated else obs
        n += len(envs)
    return n


def predict_loop_steps(env: gym.Env, actor, population, seeds: np.ndarray, seconds: float) -> int:
    """The naive evaluation: each individual loaded into an SB3 actor, each episode stepped with predict()."""
    from sb3_xddpg.common.population import vector_to_actor

    n, start = 0, time.perf_counter()
    for i, params in enumerate(population):
        vector_to_actor(params, actor)
        for seed in seeds[i]:
            obs, _ = env.reset(seed=int(seed))
            done = False
            while not done:
                action, _ = actor.predict(obs, deterministic=True)
                obs, _, terminated, truncated, _ = env.step(action)
                done = terminated or truncated
                n += 1
            if time.perf_counter() - start > seconds:
                return n
    return n


def evaluator_rate(evaluator, population, seeds: np.ndarray, repeats: int, rate: Rate | None = None) -> Rate:
    """Best of ``repeats`` evaluations (the caller has run one already, to start workers and create environments)."""
    rate = Rate() if rate is None else rate
    for _ in range(repeats):
        rate.add(*timed(lambda: evaluator.evaluate(population, seeds).n_steps))
    return rate


class Replay:
    """
    The environment cost of one evaluation: the same environments, reset with the same seeds, stepped in the same
    lockstep order with the actions the population took (read from the evaluation's transitions), no policy at all.
    Environment steps do not all cost the same: on Swimmer-v5 a policy's steadier actions bend the joints to
    their limits and make the simulator's steps dearer than with random actions; this is the limit of that work.

    :param rollout: An evaluation of the in-process evaluator (one wave, so that its rows are in lockstep order)
    :param seeds: Its seeds
    :param action_space: The environments' action space
    """

    def __init__(self, rollout, seeds: np.ndarray, action_space) -> None:
        from sb3_xddpg.common.evaluation.in_process import transition_layout

        n_episodes = seeds.shape[1]
        episode, step = transition_layout(rollout.lengths, max_envs=seeds.size)
        env = rollout.transitions.individuals * n_episodes + episode
        lengths = rollout.lengths.reshape(-1)
        actions = np.zeros((lengths.max(), seeds.size, action_space.shape[0]), dtype=np.float32)
        actions[step, env] = rollout.transitions.actions
        low, high = action_space.low, action_space.high
        self.env_actions = low + 0.5 * (actions + 1.0) * (high - low)
        self.running = [np.flatnonzero(lengths > t).tolist() for t in range(len(actions))]
        self.seeds = seeds.reshape(-1)
        self.n_steps = int(lengths.sum())
        # Individuals with an episode still running at each step: the forward passes the evaluation made.
        self.alive = [np.flatnonzero((rollout.lengths > t).any(axis=1)) for t in range(len(actions))]
        self.obs_dim = rollout.transitions.observations.shape[1]

    def env_steps(self, envs: list[gym.Env]) -> int:
        for env, seed in zip(envs, self.seeds, strict=False):
            env.reset(seed=int(seed))
        for actions, running in zip(self.env_actions, self.running, strict=True):
            for k in running:
                envs[k].step(actions[k])
        return self.n_steps

    def forward_passes(self, actor, population) -> int:
        """
        The evaluation's forward passes alone, with no environment: the same stack, shrunk with the same
        ``select`` when an individual is done, and the same batch shapes.
        """
        observations = np.zeros((len(population), len(self.seeds) // len(population), self.obs_dim), dtype=np.float32)
        stacked, alive = actor.stack(population), self.alive[0]
        for alive_now in self.alive:
            if len(alive_now) != len(alive):
                stacked, alive = actor.select(stacked, np.flatnonzero(np.isin(alive, alive_now))), alive_now
            actor.forward(stacked, observations[alive])
        return self.n_steps


def print_row(name: str, rate: Rate, limit: Rate, replay: Rate | None = None, note: str = "", cpu: bool = False) -> None:
    ratio = f"{rate.wall / limit.wall:.2f}"
    to_replay = f"{rate.wall / replay.wall:.2f}" if replay is not None else ""
    cpu_columns = f"{rate.cpu:>11,.0f} | {rate.cpu / limit.cpu:>5.2f}" if cpu else f"{'':>11} | {'':>5}"
    print(f"| {name:<34} | {rate.wall:>10,.0f} | {ratio:>5} | {to_replay:>6} | {cpu_columns} | {note:<17} |", flush=True)


def evaluation_section(env_id: str, args: argparse.Namespace) -> None:
    from sb3_xddpg.common.evaluation import InProcessEvaluator, ProcessEvaluator, RayEvaluator
    from sb3_xddpg.common.population import StackedActor

    actor, population = make_population(env_id, args.population)
    seeds = np.arange(args.population * args.episodes).reshape(args.population, args.episodes)
    print(f"\n### {env_id}: population {args.population} x {args.episodes} episodes, actor [400, 300]; {load()}\n")
    columns = f"{'steps/s':>10} | {'ratio':>5} | {'replay':>6} | {'steps/cpu-s':>11} | {'ratio':>5}"
    print(f"| {'measure':<34} | {columns} | {'note':<17} |")
    print(f"|{'-' * 36}|{'-' * 11}:|{'-' * 6}:|{'-' * 7}:|{'-' * 12}:|{'-' * 6}:|{'-' * 19}|")
    limit_envs = [gym.make(env_id) for _ in range(args.population)]
    replay_envs = [gym.make(env_id) for _ in range(seeds.size)]
    predict_env = gym.make(env_id)
    in_process = InProcessEvaluator(env_factory(env_id), actor)
    replay = Replay(in_process.evaluate(population, seeds), seeds, predict_env.action_space)
    stacked_actor = StackedActor(actor)
    pools = {n: ProcessEvaluator(env_factory(env_id), actor, n) for n in range(1, args.max_workers + 1)}
    for pool in pools.values():
        pool.evaluate(population, seeds)  # start the workers and create their environments
    # Every measure alternates with the others, round after round, and keeps its best round: on a shared machine
    # the load changes from second to second, and the ratios must compare like with like.
    limit, replayed, forward, predict, reference, single = Rate(), Rate(), Rate(), Rate(), Rate(), Rate()
    workers = {n: Rate() for n in pools}
    try:
        for _ in range(args.rounds):
            limit.add(*timed(limit_steps, limit_envs, args.seconds))
            replayed.add(*timed(replay.env_steps, replay_envs))
            forward.add(*timed(replay.forward_passes, stacked_actor, population))
            predict.add(*timed(predict_loop_steps, predict_env, actor, population, seeds, args.seconds))
            reference.add(*timed(reference_design_steps, limit_envs, stacked_actor, population, args.seconds))
            evaluator_rate(in_process, population, seeds, args.repeats, single)
            for n, pool in pools.items():
                evaluator_rate(pool, population, seeds, args.repeats, workers[n])
    finally:
        in_process.close()
        for pool in pools.values():
            pool.close()
    print_row(f"limit: {args.population} envs, random actions", limit, limit, replayed, cpu=True)
    print_row("replay: the evaluation's actions", replayed, limit, replayed, "no policy", cpu=True)
    print_row("its forward passes alone", forward, limit, replayed, "no environment", cpu=True)
    print_row("per-individual predict loop", predict, limit, replayed, cpu=True)
    print_row("reference design", reference, limit, None, f"{args.population} envs, batched", cpu=True)
    print_row("batched in-process evaluator", single, limit, replayed, cpu=True)
    for n, rate in workers.items():
        print_row(f"worker processes: {n}", rate, limit, None, f"efficiency {rate.wall / (n * single.wall):.2f}")
    if not args.skip_ray:
        import ray

        ray.init(num_cpus=args.max_workers, include_dashboard=False, log_to_driver=False)
        evaluator = RayEvaluator(env_factory(env_id), actor, args.max_workers)
        try:
            evaluator.evaluate(population, seeds)
            rate = evaluator_rate(evaluator, population, seeds, args.rounds * args.repeats)
        finally:
            evaluator.close()
            ray.shutdown()
        efficiency = rate.wall / (args.max_workers * single.wall)
        print_row(f"Ray local: {args.max_workers} actors", rate, limit, None, f"efficiency {efficiency:.2f}")
    # A lockstep evaluator in one thread does the environment steps and the forward passes one after the other:
    # their two times add up even if nothing else cost anything.
    ceiling = 1.0 / (1.0 / replayed.wall + 1.0 / forward.wall)
    print(
        f"\nceiling: replay + forward passes, no other cost: {ceiling:,.0f} steps/s = {ceiling / limit.wall:.2f} of "
        f"the limit, {ceiling / replayed.wall:.2f} of the replay"
    )
    print(
        "ratio: to the limit; replay: to the replay (the same episodes' environment steps); efficiency: "
        "throughput / (workers x in-process)"
    )


def training_section(args: argparse.Namespace) -> None:
    from stable_baselines3 import DDPG

    from sb3_xddpg import XDDPG

    env_id = "LunarLanderContinuous-v3"
    budget = args.train_steps
    print(f"\n### X-DDPG / DDPG wall time on {env_id}, default hyperparameters, learn({budget:,}); {load()}\n")
    runs = []

    def add(name: str, model, total_timesteps: int) -> tuple[object, float, float]:
        _, wall, cpu = timed(model.learn, total_timesteps)
        if hasattr(model, "close_population_evaluator"):
            model.close_population_evaluator()
        runs.append((name, model, wall, cpu))
        return model, wall, cpu

    xddpg, x_time, _ = add(f"X-DDPG learn({budget:,})", XDDPG("MlpPolicy", env_id, seed=0), budget)
    explorer_steps = xddpg.explorer_timesteps
    _, same_time, _ = add(f"DDPG learn({explorer_steps:,})", DDPG("MlpPolicy", env_id, seed=0), explorer_steps)
    ddpg, budget_time, budget_cpu = add(f"DDPG learn({budget:,})", DDPG("MlpPolicy", env_id, seed=0), budget)
    # ERL's update rule: one gradient step per environment step of a generation too, so that X-DDPG takes as many
    # updates as DDPG for the same budget; their wall time per update is then what the GA adds to the learner.
    erl, erl_time, erl_cpu = add(
        f"X-DDPG genetic_updates_per_step=1 learn({budget:,})",
        XDDPG("MlpPolicy", env_id, seed=0, genetic_updates_per_step=1.0),
        budget,
    )
    # The same X-DDPG with asynchronous generations: evaluation in one worker process while the learner trains.
    _, overlapped_time, _ = add(
        f"X-DDPG async_generations learn({budget:,})", XDDPG("MlpPolicy", env_id, seed=0, async_generations=True), budget
    )
    print(
        "| run | generations | explorer steps | evaluation steps | gradient steps | updates / env step | wall time (s) "
        "| ms / update | CPU time (s) | CPU ms / update |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name, model, wall, cpu in runs:
        explorer = getattr(model, "explorer_timesteps", model.num_timesteps)
        evaluation = getattr(model, "eval_timesteps", 0)
        per_step = model._n_updates / max(1, model.num_timesteps - model.learning_starts)
        print(
            f"| {name} | {getattr(model, 'generation', 0)} | {explorer:,} | {evaluation:,} | {model._n_updates:,} "
            f"| {per_step:.3f} | {wall:.1f} | {1000 * wall / max(1, model._n_updates):.2f} | {cpu:.1f} "
            f"| {1000 * cpu / max(1, model._n_updates):.2f} |"
        )
    updates_ratio = erl._n_updates / max(1, ddpg._n_updates)
    per_update_ratio = (erl_time / max(1, erl._n_updates)) / (budget_time / max(1, ddpg._n_updates))
    per_update_cpu_ratio = (erl_cpu / max(1, erl._n_updates)) / (budget_cpu / max(1, ddpg._n_updates))
    print(f"\nX-DDPG / DDPG at the same explorer and gradient steps: {x_time / same_time:.3f} (target <= 1.10)")
    print(f"X-DDPG / DDPG at the same learn() budget: {x_time / budget_time:.3f} (X-DDPG faster when < 1)")
    print(f"X-DDPG (genetic_updates_per_step=1) / DDPG, gradient steps: {updates_ratio:.3f} (target 0.90 .. 1.10)")
    print(f"X-DDPG (genetic_updates_per_step=1) / DDPG, wall time per gradient step: {per_update_ratio:.3f} (target <= 1.05)")
    print(f"the same in CPU time (less changed by the load than wall time): {per_update_cpu_ratio:.3f}")
    print(f"X-DDPG asynchronous / synchronous generations at the same learn() budget: {overlapped_time / x_time:.3f}")
    print("(the asynchronous run's CPU time leaves out its evaluation worker)")
    print(f"{load()}", flush=True)


def update_cost_section(args: argparse.Namespace) -> None:
    from stable_baselines3 import DDPG

    from sb3_xddpg import XDDPG

    env_id, fill, batch_size = "LunarLanderContinuous-v3", args.fill_steps, 256
    print(
        f"\n### Wall time per gradient step, X-DDPG's learner / DDPG, {env_id}, batch {batch_size}, memories filled by "
        f"learn({fill:,}); {args.update_rounds} rounds of {args.updates_per_round} updates each, alternating; {load()}\n"
    )
    # learning_starts=fill: learn() only fills the memories (X-DDPG: explorers and one or more generations).
    models = {
        "DDPG": DDPG("MlpPolicy", env_id, seed=0, learning_starts=fill, batch_size=batch_size),
        "X-DDPG": XDDPG("MlpPolicy", env_id, seed=0, learning_starts=fill, batch_size=batch_size),
    }
    for model in models.values():
        model.learn(fill)
        if hasattr(model, "close_population_evaluator"):
            model.close_population_evaluator()
    memory = models["X-DDPG"].replay_buffer
    parts = [("explorer", memory), ("genetic", memory.genetic), ("episodic", memory.episodic)]
    sizes = {name: part.size() for name, part in parts if part is not None}
    print(f"X-DDPG memories: {sizes}; DDPG replay buffer: {models['DDPG'].replay_buffer.size()}")
    wall = {name: [] for name in models}
    cpu = {name: [] for name in models}
    for round_ in range(args.update_rounds):
        order = list(models) if round_ % 2 == 0 else list(models)[::-1]
        for name in order:
            _, round_wall, round_cpu = timed(models[name].train, args.updates_per_round, batch_size)
            wall[name].append(round_wall)
            cpu[name].append(round_cpu)
    n = args.updates_per_round
    print("| model | updates | ms / update (wall) | ms / update (CPU) |")
    print("|---|---:|---:|---:|")
    for name in models:
        print(
            f"| {name} | {n * len(wall[name]):,} | {1000 * sum(wall[name]) / (n * len(wall[name])):.2f} "
            f"| {1000 * sum(cpu[name]) / (n * len(cpu[name])):.2f} |"
        )
    rounds = np.array(wall["X-DDPG"]) / np.array(wall["DDPG"])
    print(
        f"\nX-DDPG / DDPG, wall time per gradient step at equal updates: {sum(wall['X-DDPG']) / sum(wall['DDPG']):.3f} "
        f"(rounds: median {np.median(rounds):.3f}, min {rounds.min():.3f}, max {rounds.max():.3f}; target <= 1.05)"
    )
    print(f"the same in CPU time: {sum(cpu['X-DDPG']) / sum(cpu['DDPG']):.3f}; {load()}", flush=True)


def bridges_cost_section(args: argparse.Namespace) -> None:
    from sb3_xddpg import XDDPG
    from sb3_xddpg.xtd3.bridges import pull_toward

    env_id, fill, batch_size, n_updates = "LunarLanderContinuous-v3", args.fill_steps, 256, args.updates_per_round
    print(
        f"\n### What the bridges add to a generation, {env_id}, [400, 300], batch {batch_size}, memories filled by "
        f"learn({fill:,}); {args.update_rounds} rounds, alternating; {load()}\n"
    )
    model = XDDPG(
        "MlpPolicy", env_id, seed=0, learning_starts=fill, batch_size=batch_size, policy_kwargs=dict(net_arch=[400, 300]),
        guided_fraction=0.5, prescreen_candidates=10, elite_pull=0.1,
    )  # fmt: skip
    model.learn(fill)
    model.close_population_evaluator()
    n_offspring = model.population_size - model.n_elites
    children = model.population[th.randint(model.population_size, (model.prescreen_candidates * n_offspring,))]
    target = model.population[0]
    updates = f"{n_updates} learner updates"
    parts = {
        updates: lambda: model.train(n_updates, batch_size),
        "guided offspring (guided_fraction 0.5)": lambda: model.search.guide_offspring(model.bridge.train_on_critic, 0.5),
        f"critic screen of {len(children)} children (prescreen_candidates 10)": lambda: model.bridge.screen(True)["score"](
            children
        ),
        "pull toward the champion (elite_pull)": lambda: pull_toward(model.actor, target, 0.1),
    }
    cpu = {name: 0.0 for name in parts}  # CPU time, which the load changes less than the wall time
    for round_ in range(args.update_rounds):
        for name in list(parts) if round_ % 2 == 0 else list(parts)[::-1]:
            cpu[name] += timed(parts[name])[2]
    update_cpu = cpu[updates] / (n_updates * args.update_rounds)
    generation_cpu = model.generation_freq * update_cpu  # gradient_steps=-1: one update per explorer step
    print(f"| part | CPU s per generation | share of the generation's {model.generation_freq:,} updates |")
    print("|---|---:|---:|")
    for name in list(parts)[1:]:
        per_generation = cpu[name] / args.update_rounds
        print(f"| {name} | {per_generation:.3f} | {per_generation / generation_cpu:.3f} |")
    print(f"\none learner update: {1000 * update_cpu:.2f} ms CPU; {load()}", flush=True)


MEMORY_SCRIPT = """
import sys, torch as th
th.set_num_threads(1)
from sb3_xddpg import XDDPG
model = XDDPG("MlpPolicy", "LunarLanderContinuous-v3", seed=0)
model.learn(int(sys.argv[1]))
memories = {name: getattr(model.replay_buffer, name, None) for name in ("genetic", "episodic")}
nbytes = lambda buffer: sum(v.nbytes for v in vars(buffer).values() if hasattr(v, "nbytes"))
print("explorer memory allocated: %.0f MiB" % (nbytes(model.replay_buffer) / 2**20))
for name, memory in memories.items():
    if memory is not None:
        print("%s memory allocated: %.0f MiB (dtype %s)" % (name, nbytes(memory) / 2**20, memory.observations.dtype))
print("explorer memory dtype:", model.replay_buffer.observations.dtype)
# VmHWM, not getrusage's ru_maxrss: Linux carries ru_maxrss over an exec from the process that forked this one,
# so it would report the benchmark's own (larger) memory instead of this run's.
with open("/proc/self/status") as status:
    peak = next(int(line.split()[1]) for line in status if line.startswith("VmHWM:"))
print("peak RSS: %.0f MiB" % (peak / 1024))
"""


def memory_section(args: argparse.Namespace) -> None:
    print(f"\n### Peak memory of a default X-DDPG run on LunarLanderContinuous-v3, learn({args.memory_steps:,}); {load()}\n")
    output = subprocess.run(
        [sys.executable, "-c", MEMORY_SCRIPT, str(args.memory_steps)], capture_output=True, text=True, check=True
    ).stdout
    print(output.strip())
    print(
        "(numpy allocates the memories' pages as they fill: 'allocated' is what full memories would occupy, "
        "the peak RSS is what this run touched)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="short run: fewer repeats and training steps")
    parser.add_argument("--envs", nargs="+", default=list(ENV_IDS), help="environments of the evaluation section")
    parser.add_argument("--population", type=int, default=10)
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--max-workers", type=int, default=os.cpu_count() or 1, help="largest worker count tried")
    parser.add_argument("--skip-evaluation", action="store_true", help="skip the evaluation throughput section")
    parser.add_argument("--skip-ray", action="store_true")
    parser.add_argument("--skip-training", action="store_true")
    parser.add_argument("--skip-bridges", action="store_true")
    parser.add_argument("--skip-memory", action="store_true")
    parser.add_argument("--skip-update-cost", action="store_true")
    args = parser.parse_args()
    args.seconds = 1.0 if args.quick else 2.0
    args.rounds = 2 if args.quick else 3
    args.repeats = 2 if args.quick else 3
    args.train_steps = 15_000 if args.quick else 30_000
    args.memory_steps = 10_000 if args.quick else 30_000
    args.fill_steps = 10_000 if args.quick else 20_000
    args.update_rounds = 6 if args.quick else 10
    args.updates_per_round = 200

    th.set_num_threads(1)
    print(f"# benchmarks/throughput.py{' --quick' if args.quick else ''}\n\n{machine()}\n{load()}")
    for env_id in [] if args.skip_evaluation else args.envs:
        evaluation_section(env_id, args)
    if not args.skip_training:
        training_section(args)
    if not args.skip_update_cost:
        update_cost_section(args)
    if not args.skip_bridges:
        bridges_cost_section(args)
    if not args.skip_memory:
        memory_section(args)


if __name__ == "__main__":
    main()
