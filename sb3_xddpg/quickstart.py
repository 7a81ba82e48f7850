"""
The README's first command: a short, real X-DDPG training on LunarLanderContinuous-v3 with the default
hyperparameters, then a 20-episode evaluation of the DDPG actor and of the population's champion.

    python -m sb3_xddpg.quickstart [--timesteps N] [--seed S] [--save PATH]
"""

import argparse
import time

import gymnasium as gym
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

from sb3_xddpg import XDDPG


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="LunarLanderContinuous-v3", help="Gymnasium env id")
    parser.add_argument("--timesteps", type=int, default=50_000, help="Environment steps, explorers' and evaluations'")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--save", default="xddpg_quickstart", help="Where to save the model (.zip added)")
    args = parser.parse_args(argv)

    model = XDDPG("MlpPolicy", args.env, seed=args.seed, verbose=0)
    if args.timesteps <= model.generation_freq:
        parser.error(
            f"--timesteps must be above generation_freq={model.generation_freq} explorer steps, so that a generation "
            f"runs and there is a champion to evaluate; got {args.timesteps}"
        )
    env = Monitor(gym.make(args.env))
    # The untrained actor's return, so that what the training changed is visible.
    initial_mean, initial_std = evaluate_policy(model, env, n_eval_episodes=20)
    start = time.perf_counter()
    model.learn(args.timesteps, progress_bar=True)
    wall = time.perf_counter() - start
    model.save(args.save)

    agent_mean, agent_std = evaluate_policy(model, env, n_eval_episodes=20)
    champion_mean, champion_std = evaluate_policy(model.champion, env, n_eval_episodes=20)
    print(
        f"{args.env}: {model.num_timesteps} env steps ({model.explorer_timesteps} explorers, "
        f"{model.eval_timesteps} GA evaluations, {model.generation} generations) in {wall:.0f} s\n"
        f"DDPG actor: {agent_mean:.1f} +- {agent_std:.1f} over 20 episodes "
        f"(untrained: {initial_mean:.1f} +- {initial_std:.1f})\n"
        f"champion (held-out fitness {float(model.champion_fitness):.1f} over {len(model.champion_returns)} episodes, "
        f"generation {model.champion_generation}): "
        f"{champion_mean:.1f} +- {champion_std:.1f} over 20 episodes\n"
        f"saved to {args.save}.zip"
    )


if __name__ == "__main__":
    main()
