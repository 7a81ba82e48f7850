"""
``xddpg`` / ``python -m sb3_xddpg``: rl-baselines3-zoo's train, enjoy and tune with this package's algorithms
registered (xddpg, aeddpg, xtd3, aetd3, ga).

    xddpg train [rl_zoo3 train flags]     # e.g. --algo xddpg --env Pendulum-v1 -n 5000 --seed 0
    xddpg enjoy [rl_zoo3 enjoy flags] [--champion] [--record]
    xddpg tune  [rl_zoo3 train flags]     # train with -optimize: --n-trials, --sampler, --pruner, ...

Every rl_zoo3 flag passes through unchanged; the defaults that differ from the zoo's: ``--algo`` is ``xddpg``,
``-conf`` is this package's ``zoo_configs/<algo>.yml`` when there is one (xddpg, aeddpg, xtd3, aetd3, ga, ddpg,
td3; for ddpg and td3 only when it has an entry for ``--env``, else rl_zoo3's own hyperparameters, as
``xddpg train --algo ddpg --env MountainCarContinuous-v0``), and enjoy's ``-f`` is ``logs`` (where train writes).
``enjoy --champion`` acts with the population's best individual (xddpg, xtd3, ga) instead of the learner's agent;
``enjoy --record`` records a video with the zoo's ``record_video`` (its flags: ``-o`` output folder, ``-n`` video
length, ...). ``xddpg enjoy --help`` lists these two, then rl_zoo3's flags.
"""

import argparse
import importlib.util
import runpy
import sys
from collections.abc import Callable, Sequence

from sb3_xddpg import zoo

COMMANDS = ("train", "enjoy", "tune")
DEFAULT_ALGO = "xddpg"


def _find_flag(argv: Sequence[str], *names: str) -> str | None:
    """:return: The last value in ``argv`` of the option spelt ``names`` (``--x v`` or ``--x=v``), or None if absent"""
    value = None
    for i, arg in enumerate(argv):
        for name in names:
            if arg == name and i + 1 < len(argv):
                value = argv[i + 1]
            elif arg.startswith(name + "="):
                value = arg[len(name) + 1 :]
    return value


def covers(config: str, env: str) -> bool:
    """
    :param config: A hyperparameters YAML of the zoo's form (one entry per env id)
    :param env: The ``--env`` value
    :return: Whether the zoo finds hyperparameters for ``env`` in it: an entry under its id, or a ``default`` one
    """
    import yaml  # rl_zoo3's dependency, as the import below
    from rl_zoo3.utils import EnvironmentName

    with open(config) as file:
        entries = yaml.safe_load(file) or {}
    return EnvironmentName(env).gym_id in entries or "default" in entries


def zoo_arguments(command: str, argv: Sequence[str]) -> list[str]:
    """
    The arguments rl_zoo3 receives for one of our commands: the user's, plus our defaults for what is missing.

    :param command: One of :data:`COMMANDS`
    :param argv: The user's arguments after the command
    :return: Arguments for rl_zoo3's parser
    :raises FileNotFoundError: if ``--algo`` is one of ours, no ``-conf`` is given and ``zoo_configs/`` is missing
    """
    # zoo_configs/ddpg.yml and td3.yml hold the SB3 baselines beside ours on the package's envs; on any other env
    # the zoo's own file of its algorithm (rl_zoo3/hyperparams/<algo>.yml) answers, as without this package.
    args = list(argv)
    algo = _find_flag(args, "--algo")
    if algo is None:
        algo = DEFAULT_ALGO
        args = ["--algo", algo, *args]
    if command in ("train", "tune"):
        env = _find_flag(args, "--env")
        if _find_flag(args, "-conf", "--conf-file") is None:
            config = zoo.config_path(algo)
            # Ours covers our algorithms on any env (the zoo's error names a missing entry), SB3's only where it has one.
            theirs = algo not in zoo.ZOO_ALGOS and env is not None and config.is_file() and not covers(str(config), env)
            if config.is_file() and not theirs:
                args += ["-conf", str(config)]
            elif algo in zoo.ZOO_ALGOS:
                # Otherwise the zoo would look for rl_zoo3/hyperparams/<algo>.yml, which does not exist.
                raise FileNotFoundError(
                    f"No config for --algo {algo}: {zoo.config_path(algo)} is missing (zoo_configs/ ships with the "
                    "source tree; install with pip install -e <repo>) or pass -conf FILE"
                )
        if command == "tune" and "-optimize" not in args and "--optimize-hyperparameters" not in args:
            args.append("--optimize-hyperparameters")
    elif _find_flag(args, "-f", "--folder") is None:
        args += ["-f", "logs"]
    return args


def _run_with_argv(prog: str, argv: list[str], function: Callable[[], object]) -> None:
    # rl_zoo3's scripts parse sys.argv themselves.
    saved = sys.argv
    sys.argv = [prog, *argv]
    try:
        function()
    finally:
        sys.argv = saved


def train(argv: Sequence[str], command: str = "train") -> None:
    """
    Run rl_zoo3's ``train`` (``command="tune"``: with ``--optimize-hyperparameters``).

    :param argv: rl_zoo3 train flags
    :param command: ``"train"`` or ``"tune"``
    """
    from rl_zoo3.train import train as zoo_train

    _run_with_argv(f"xddpg {command}", zoo_arguments(command, argv), zoo_train)


def enjoy(argv: Sequence[str]) -> None:
    """
    Run rl_zoo3's ``enjoy`` (or ``record_video`` with ``--record``) on a trained agent or its champion.

    :param argv: rl_zoo3 enjoy (or record_video) flags, plus ``--champion`` and ``--record``
    """
    parser = argparse.ArgumentParser(prog="xddpg enjoy", add_help=False)
    parser.add_argument("--champion", action="store_true", help="Act with the population's champion (xddpg, xtd3, ga)")
    parser.add_argument("--record", action="store_true", help="Record a video with rl_zoo3's record_video")
    ours, rest = parser.parse_known_args(argv)
    if "-h" in rest or "--help" in rest:
        # rl_zoo3's parser prints its own help and exits: ours first, so that --help lists every flag enjoy takes.
        print(f"xddpg enjoy's own flags (the others are rl_zoo3's, below):\n{parser.format_help().split(chr(10), 1)[1]}")
    args = zoo_arguments("enjoy", rest)
    algo = _find_flag(args, "--algo")
    assert algo is not None  # zoo_arguments always sets it
    with zoo.enjoy_loader(algo, ours.champion):
        if ours.record:
            # record_video is a script (its code runs under __main__): run it in this process, where
            # the registration and the loader are in place.
            _run_with_argv("xddpg enjoy --record", args, lambda: runpy.run_module("rl_zoo3.record_video", run_name="__main__"))
        else:
            from rl_zoo3.enjoy import enjoy as zoo_enjoy

            _run_with_argv("xddpg enjoy", args, zoo_enjoy)


def main(argv: Sequence[str] | None = None) -> None:
    """
    Entry point of ``xddpg`` and ``python -m sb3_xddpg``.

    :param argv: Arguments (None: ``sys.argv[1:]``)
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return
    command, rest = argv[0], argv[1:]
    if command not in COMMANDS:
        raise SystemExit(f"xddpg: unknown command {command!r}; choose one of {list(COMMANDS)} (xddpg --help)")
    if importlib.util.find_spec("rl_zoo3") is None:
        raise SystemExit(f"xddpg {command} runs rl-baselines3-zoo, which is not installed: pip install 'sb3-xddpg[zoo]'")
    if command == "enjoy":
        enjoy(rest)
    else:
        train(rest, command)


if __name__ == "__main__":
    main()
