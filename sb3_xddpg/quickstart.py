"""
The README's first command: a short, real X-DDPG training on Pendulum-v1 with the default hyperparameters and a
progress bar, then a 20-episode evaluation of the deployed policy (``model.champion``) and of the DDPG actor, beside
the untrained actor's.

    python -m sb3_xddpg.quickstart [--env ID] [--timesteps N] [--seed S] [--save PATH]
"""

import argparse
import time
from pathlib import Path
from typing import cast

import gymnasium as gym
import torch as th
from gymnasium import spaces
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

from sb3_xddpg import XDDPG
from sb3_xddpg.common.budget import StepBudget, episode_step_limit

#: Envs the quickstart runs on as installed (Box actions), for its error messages.
EXAMPLE_ENVS = "Pendulum-v1 (the default), MountainCarContinuous-v0 or LunarLanderContinuous-v3"


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """The module's docstring as written, and every option's default in ``--help``."""


def check_env_id(parser: argparse.ArgumentParser, env_id: str) -> None:
    """
    Exit through ``parser.error`` (status 2, the usage and the message) unless ``env_id`` makes an env X-DDPG trains on.

    :param parser: The quickstart's parser
    :param env_id: What ``--env`` was given
    """
    try:
        env = gym.make(env_id)
    except gym.error.Error as error:  # unknown id, namespace or version, a missing dependency, a malformed id
        parser.error(
            f"--env {env_id!r} is not an env this Gymnasium can make ({error}); allowed: the id of a registered "
            f"Gymnasium env with a Box (continuous) action space, such as {EXAMPLE_ENVS}"
        )
    action_space = env.action_space
    env.close()
    if not isinstance(action_space, spaces.Box):
        parser.error(
            f"--env {env_id!r} has the action space {action_space}: X-DDPG needs a Box (continuous) action space; "
            f"allowed: the id of such an env, as {EXAMPLE_ENVS}"
        )


def save_path(name: str) -> Path:
    """
    :param name: The ``--save`` argument
    :return: The file the model is saved to: ``name``, with ``.zip`` added when it has no suffix, as SB3's ``save`` does
    """
    path = Path(name)
    return path if path.suffix else path.with_name(f"{path.name}.zip")


def minimum_timesteps(model: XDDPG) -> int | None:
    """
    The smallest budget in which the budget rule lets ``model``'s first generation run whole, and so crown a champion.

    :param model: A new model, with its env
    :return: That budget, None when the env's episodes have no ``TimeLimit`` (the cost is then unknown)
    """
    cost, length = model.budget.expected_generation_cost(), episode_step_limit(model.env)
    if cost is None or length is None:
        return None
    needed = model.first_generation_wait + model.generation_interval + cost
    priced = StepBudget()
    priced.setup(model.budget.settings, model.champion_state, model.budget.n_final_challengers, length)
    priced.longest_episode = length
    total = needed
    while total - priced.final_challenge_reserve(total) < needed:  # the reserve grows with the budget: a fixed point
        total = needed + priced.final_challenge_reserve(total)
    return total


def main(argv: list[str] | None = None) -> None:
    """
    Train, save and evaluate as the module's docstring says.

    :param argv: The command line's arguments (None: ``sys.argv[1:]``)
    """
    # One torch thread: the small networks gain nothing from more, and two threads contending for the one core another
    # process leaves free made the default run take 779 s instead of 135 s on 2 cores.
    th.set_num_threads(1)
    parser = argparse.ArgumentParser(
        prog="python -m sb3_xddpg.quickstart", description=__doc__, formatter_class=_HelpFormatter
    )
    parser.add_argument("--env", default="Pendulum-v1", help="Gymnasium env id, with a Box (continuous) action space")
    parser.add_argument("--timesteps", type=int, default=20_000, help="Environment steps, explorers' and evaluations'")
    parser.add_argument("--seed", type=int, default=0, help="Seed of the model and its envs, in [0, 2**32 - 1]")
    parser.add_argument(
        "--save", default="xddpg_quickstart", help="Where to save the model (.zip added to a name without a suffix)"
    )
    args = parser.parse_args(argv)
    if not 0 <= args.seed < 2**32:
        parser.error(f"--seed must be an integer in [0, 2**32 - 1] (numpy's seeds), got {args.seed}")
    check_env_id(parser, args.env)

    model = XDDPG("MlpPolicy", args.env, seed=args.seed, verbose=0)
    floor = minimum_timesteps(model)
    if floor is None:
        parser.error(f"--env {args.env!r} has no TimeLimit: the cost of a generation is unknown, and none would run")
    if args.timesteps < floor:
        parser.error(
            f"--timesteps must be at least {floor} on {args.env}: generation_freq={model.generation_freq} explorer "
            f"steps, then room for a generation of about {model.budget.expected_generation_cost()} env steps beside "
            f"the final challenge's, so that it runs and crowns a champion to evaluate; got {args.timesteps}"
        )
    env = Monitor(gym.make(args.env))
    # The untrained actor's return, so that what the training changed is visible.
    initial_mean, initial_std = evaluate_policy(model, env, n_eval_episodes=20)
    start = time.perf_counter()
    model.learn(args.timesteps, progress_bar=True)
    wall = time.perf_counter() - start
    saved = save_path(args.save)
    model.save(saved)

    deployed_mean, deployed_std = evaluate_policy(model.champion, env, n_eval_episodes=20)
    gain = cast(float, deployed_mean) - cast(float, initial_mean)  # floats without return_episode_rewards
    agent_mean, agent_std = evaluate_policy(model, env, n_eval_episodes=20)
    print(
        f"{args.env}: {model.num_timesteps} env steps ({model.explorer_timesteps} explorers, "
        f"{model.eval_timesteps} GA evaluations, {model.generation} generations) in {wall:.0f} s\n"
        f"deployed policy (model.champion): {deployed_mean:.1f} +- {deployed_std:.1f} over 20 episodes, "
        f"{gain:+.1f} from the untrained actor's {initial_mean:.1f} +- {initial_std:.1f}\n"
        f"DDPG actor: {agent_mean:.1f} +- {agent_std:.1f}\n"
        f"saved to {saved}"
    )


if __name__ == "__main__":
    main()
