"""
Command line of the study::

    python -m sb3_xddpg.study run --env LunarLanderContinuous-v3 --budget 60000 --seeds 0 1 2 --out results
    python -m sb3_xddpg.study report --out results --figures docs/figures --table docs/results_table.md
    python -m sb3_xddpg.study rerun docs/study_data/Swimmer-v5 --as-of 0.1.0 --out rerun_30k

``run`` trains every algorithm for every seed (skipping completed runs, so the same command resumes a study
cut short); ``report`` draws the four figures and writes the table from whatever runs the folder holds; ``rerun``
trains again, with today's code, the runs whose ``config.json`` a file or folder holds, each with the settings it
was made with (the defaults changed since pinned: :mod:`sb3_xddpg.study.rerun`).
"""

import argparse
import json
import os
import sys
from typing import Any

import gymnasium as gym
from gymnasium import spaces

from sb3_xddpg.study.config import ALGORITHMS, PAPER_ALGORITHMS, StudyConfig
from sb3_xddpg.study.rerun import STAGES, config_files, rerun_config
from sb3_xddpg.study.runner import run_study

MAX_SEED = 2**32 - 1
"""The largest seed: SB3 and numpy take seeds in ``[0, 2**32 - 1]``."""


def layer_size(text: str) -> int:
    """
    :param text: One value of ``--net-arch``
    :return: It as a hidden layer size
    :raises argparse.ArgumentTypeError: unless it is a positive integer (argparse names ``--net-arch`` in the error)
    """
    try:
        size = int(text)
    except ValueError:
        size = 0
    if size < 1:
        raise argparse.ArgumentTypeError(f"a hidden layer size must be a positive integer, got {text!r}")
    return size


def seed_value(text: str) -> int:
    """
    :param text: One value of ``--seeds``
    :return: It as a seed
    :raises argparse.ArgumentTypeError: unless it is an integer in ``[0, 2**32 - 1]`` (argparse names ``--seeds``)
    """
    try:
        seed = int(text)
    except ValueError:
        seed = -1
    if not 0 <= seed <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"a seed must be an integer in [0, 2**32 - 1], got {text!r}")
    return seed


def budget_value(text: str) -> int:
    """
    :param text: The value of ``--budget``
    :return: It as a number of environment steps
    :raises argparse.ArgumentTypeError: unless it is a positive integer (argparse names ``--budget``)
    """
    try:
        budget = int(text)
    except ValueError:
        budget = 0
    if budget < 1:
        raise argparse.ArgumentTypeError(f"the budget must be a positive integer of environment steps, got {text!r}")
    return budget


def algorithm_kwargs_value(text: str) -> dict[str, dict[str, Any]]:
    """
    :param text: The value of ``--algorithm-kwargs``: a JSON object of constructor arguments per algorithm
    :return: It as :attr:`StudyConfig.algorithm_kwargs`
    :raises argparse.ArgumentTypeError: unless it is such an object of objects
    """
    try:
        value = json.loads(text)
    except json.JSONDecodeError as error:
        raise argparse.ArgumentTypeError(f"not JSON ({error}): {text!r}") from error
    if not isinstance(value, dict) or not all(isinstance(kwargs, dict) for kwargs in value.values()):
        raise argparse.ArgumentTypeError(
            f'a JSON object of constructor arguments per algorithm, such as \'{{"XDDPG": {{"mutation_sigma": 0.02}}}}\', '
            f"got {text!r}"
        )
    return value


def check_env_id(parser: argparse.ArgumentParser, env_id: str) -> None:
    """
    Exit through ``parser.error`` (status 2) unless ``env_id`` makes an env with Box actions, as the study needs.

    :param parser: The ``run`` command's parser
    :param env_id: What ``--env`` was given
    """
    try:
        env = gym.make(env_id)
    except gym.error.Error as error:  # unknown id, namespace or version, a missing dependency, a malformed id
        parser.error(f"--env {env_id!r} is not an env this Gymnasium can make ({error})")
    action_space = env.action_space
    env.close()
    if not isinstance(action_space, spaces.Box):
        parser.error(
            f"--env {env_id!r} has the action space {action_space}: the study's algorithms need a Box (continuous) "
            "action space"
        )


def add_run_arguments(run: argparse.ArgumentParser, defaults: StudyConfig) -> None:
    """
    :param run: The ``run`` command's parser, given its arguments here
    :param defaults: The study settings whose values are the arguments' defaults
    """
    run.add_argument("--env", required=True, help="Gymnasium env id")
    run.add_argument("--budget", type=budget_value, required=True, help="environment steps per run, all steps counted")
    run.add_argument("--seeds", type=seed_value, nargs="+", default=[0, 1, 2], help="in [0, 2**32 - 1]")
    run.add_argument(
        "--algorithms", nargs="+", default=list(PAPER_ALGORITHMS), choices=ALGORITHMS, help="default: the paper's five"
    )
    run.add_argument("--out", default=defaults.out, help="results folder")
    run.add_argument("--label", default=None, help="name of the env's folder (default: env id [+ gamma])")
    run.add_argument(
        "--net-arch", type=layer_size, nargs="+", default=defaults.net_arch, help="hidden layer sizes of every net"
    )
    run.add_argument("--gamma", type=float, default=defaults.gamma)
    add_population_arguments(run, defaults)
    run.add_argument("--n-explorers", type=int, default=defaults.n_explorers, help="envs of AE-DDPG and X-DDPG")
    run.add_argument("--learning-starts", type=int, default=defaults.learning_starts)
    run.add_argument("--batch-size", type=int, default=defaults.batch_size)
    run.add_argument("--buffer-size", type=int, default=defaults.buffer_size)
    run.add_argument("--ars-n-delta", type=int, default=defaults.ars_n_delta)
    run.add_argument("--evaluator", default=defaults.evaluator, help="GA / X-DDPG population evaluator")
    run.add_argument("--eval-freq", type=int, default=defaults.eval_freq, help="env steps between learning-curve points")
    run.add_argument("--n-curve-episodes", type=int, default=defaults.n_curve_episodes)
    run.add_argument("--n-distribution-episodes", type=int, default=defaults.n_distribution_episodes)
    run.add_argument(
        "--checkpoint-freq",
        type=int,
        default=defaults.checkpoint_freq,
        help="env steps between two checkpoints of a run in progress (0: none)",
    )
    run.add_argument(
        "--algorithm-kwargs",
        type=algorithm_kwargs_value,
        default={},
        help='further constructor arguments per algorithm, JSON: \'{"XDDPG": {"mutation_sigma": 0.02}}\'',
    )
    run.add_argument("--quiet", action="store_true", help="no progress lines")
    run.add_argument("--report", action="store_true", help="write the figures and table into --out afterwards")


def add_population_arguments(run: argparse.ArgumentParser, defaults: StudyConfig) -> None:
    """
    :param run: The ``run`` command's parser, given here the arguments of the GA / X-DDPG population
    :param defaults: The study settings whose values are the arguments' defaults
    """
    run.add_argument("--population-size", type=int, default=defaults.population_size)
    run.add_argument("--n-eval-episodes", type=int, default=defaults.n_eval_episodes, help="episodes per scalar fitness")
    run.add_argument(
        "--generation-freq", type=int, default=defaults.generation_freq, help="X-DDPG explorer steps per generation"
    )
    run.add_argument(
        "--genetic-updates-per-step",
        type=float,
        default=defaults.genetic_updates_per_step,
        help="X-DDPG gradient steps per env step of a generation",
    )
    run.add_argument("--n-champion-candidates", type=int, default=defaults.n_champion_candidates)
    run.add_argument(
        "--champion-eval-episodes",
        type=int,
        default=defaults.champion_eval_episodes,
        help="held-out episodes per champion challenger (0: best scalar fitness ever)",
    )
    run.add_argument(
        "--common-random-numbers",
        action=argparse.BooleanOptionalAction,
        default=defaults.common_random_numbers,
        help="GA / X-DDPG: all individuals of a generation play the same start states (default: each"
        " algorithm's own, on for GA, off for X-DDPG)",
    )


def add_report_arguments(report: argparse.ArgumentParser, defaults: StudyConfig) -> None:
    """
    :param report: The ``report`` command's parser, given its arguments here
    :param defaults: The study settings whose results folder is ``--out``'s default
    """
    report.add_argument("--out", default=defaults.out, help="results folder")
    report.add_argument("--figures", default=None, help="folder of the PNG figures (default: <out>/figures)")
    report.add_argument("--table", default=None, help="markdown table file (default: <out>/table.md)")


def add_rerun_arguments(rerun: argparse.ArgumentParser) -> None:
    """:param rerun: The ``rerun`` command's parser, given its arguments here"""
    rerun.add_argument("config", help="a run's config.json, its folder, or a folder of runs (every config.json below)")
    rerun.add_argument("--out", required=True, help="results folder of the rerun (the runs' layout under it)")
    rerun.add_argument(
        "--as-of",
        choices=STAGES,
        default=None,
        help="the code's state the runs were made with, for a config.json that does not record it (its 'as_of')",
    )
    rerun.add_argument("--seeds", type=seed_value, nargs="+", default=None, help="default: each run's own")
    rerun.add_argument("--dry-run", action="store_true", help="print each rerun's settings as JSON, train nothing")
    rerun.add_argument("--quiet", action="store_true", help="no progress lines")


def build_parser() -> argparse.ArgumentParser:
    """:return: The parser of ``python -m sb3_xddpg.study`` and its ``run``, ``report`` and ``rerun`` commands"""
    parser = argparse.ArgumentParser(prog="python -m sb3_xddpg.study", description=__doc__.split("::")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    defaults = StudyConfig(env_id="", budget=1, seeds=[0])
    run = commands.add_parser("run", help="train the algorithms on one env (resumable)")
    report = commands.add_parser("report", help="figures and table from a results folder")
    rerun = commands.add_parser("rerun", help="train published runs again from their config.json")
    add_run_arguments(run, defaults)
    add_report_arguments(report, defaults)
    add_rerun_arguments(rerun)
    for command in (run, report, rerun):
        command.set_defaults(command_parser=command)  # whose error() gives the command's usage
    return parser


def rerun(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    """
    Train again every run ``args.config`` names (:func:`~sb3_xddpg.study.rerun.rerun_config`), or print its settings.

    :param parser: The ``rerun`` command's parser, for its errors
    :param args: Its arguments
    :return: The exit status
    """
    try:
        configs = [rerun_config(path, args.out, args.as_of, args.seeds) for path in config_files(args.config)]
    except (OSError, ValueError) as error:
        parser.error(str(error))
    for config in configs:
        config.verbose = 0 if args.quiet else 1
        if args.dry_run:
            print(json.dumps({**vars(config), "verbose": config.verbose}))
        else:
            run_study(config)
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    command_parser = args.command_parser
    if args.command == "rerun":
        return rerun(command_parser, args)
    if args.command == "report" and not os.path.isdir(args.out):
        command_parser.error(f"--out {args.out!r} is not a folder: report reads the runs of a results folder")
    if args.command == "run":
        check_env_id(command_parser, args.env)
        config = StudyConfig(
            env_id=args.env,
            budget=args.budget,
            seeds=args.seeds,
            algorithms=args.algorithms,
            out=args.out,
            label=args.label,
            net_arch=args.net_arch,
            gamma=args.gamma,
            population_size=args.population_size,
            n_eval_episodes=args.n_eval_episodes,
            generation_freq=args.generation_freq,
            genetic_updates_per_step=args.genetic_updates_per_step,
            n_champion_candidates=args.n_champion_candidates,
            champion_eval_episodes=args.champion_eval_episodes,
            common_random_numbers=args.common_random_numbers,
            n_explorers=args.n_explorers,
            learning_starts=args.learning_starts,
            batch_size=args.batch_size,
            buffer_size=args.buffer_size,
            ars_n_delta=args.ars_n_delta,
            evaluator=args.evaluator,
            eval_freq=args.eval_freq,
            n_curve_episodes=args.n_curve_episodes,
            n_distribution_episodes=args.n_distribution_episodes,
            checkpoint_freq=args.checkpoint_freq,
            algorithm_kwargs=args.algorithm_kwargs,
            verbose=0 if args.quiet else 1,
        )
        run_study(config)
        if not args.report:
            return 0
    from sb3_xddpg.study.plots import write_report  # matplotlib only when a report is asked for

    write_report(args.out, figures_dir=getattr(args, "figures", None), table_path=getattr(args, "table", None))
    return 0


if __name__ == "__main__":
    sys.exit(main())
