"""
The README's first command: a short, real X-DDPG training on Pendulum-v1 with the default hyperparameters and a
progress bar, then a 20-episode evaluation of the deployed policy (``model.champion``) and of the DDPG actor, beside
the untrained actor's.

    python -m sb3_xddpg.quickstart [--env ID] [--timesteps N] [--seed S] [--save PATH]
"""

import argparse
import time
from typing import cast

import gymnasium as gym
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

from sb3_xddpg import XDDPG


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="Pendulum-v1", help="Gymnasium env id")
    parser.add_argument("--timesteps", type=int, default=20_000, help="Environment steps, explorers' and evaluations'")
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

    deployed_mean, deployed_std = evaluate_policy(model.champion, env, n_eval_episodes=20)
    gain = cast(float, deployed_mean) - cast(float, initial_mean)  # floats without return_episode_rewards
    agent_mean, agent_std = evaluate_policy(model, env, n_eval_episodes=20)
    print(
        f"{args.env}: {model.num_timesteps} env steps ({model.explorer_timesteps} explorers, "
        f"{model.eval_timesteps} GA evaluations, {model.generation} generations) in {wall:.0f} s\n"
        f"deployed policy (model.champion): {deployed_mean:.1f} +- {deployed_std:.1f} over 20 episodes, "
        f"{gain:+.1f} from the untrained actor's {initial_mean:.1f} +- {initial_std:.1f}\n"
        f"DDPG actor: {agent_mean:.1f} +- {agent_std:.1f}\n"
        f"saved to {args.save}.zip"
    )


if __name__ == "__main__":
    main()
