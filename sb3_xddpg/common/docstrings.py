"""
Parameter docs written once: :func:`with_ga_parameters` puts the GA's into a class docstring at each line
``.. GA parameters: <first> to <last>`` (a reST comment), :func:`as_special_case_of` a TD3 class's into its DDPG case's.
"""

import inspect
import re
import textwrap
from collections.abc import Callable
from typing import TypeVar

from sb3_xddpg.common.checks import GA_ARGUMENTS

GA_PARAMETER_DOCS = {
    "population_size": "Number of individuals (>= 2)",
    "n_eval_episodes": "Episodes per individual per generation; scalar fitness is their mean return (>= 1)",
    "elite_fraction": "Fraction of the population kept unchanged, in [0, 1), leaving at least one offspring",
    "tournament_size": "Contestants per selection tournament, in [1, population_size]",
    "crossover_prob": "Probability that an offspring is a crossover of two parents, in [0, 1]",
    "mutation_sigma": "Standard deviation of the Gaussian mutation noise (>= 0)",
    "mutation_rate": "Probability that a gene is mutated, in [0, 1]",
    "n_champion_candidates": (
        "Individuals of each generation that challenge the champion on held-out episodes, in [1, population_size]: "
        "the fittest by scalar fitness (with XDDPG and XTD3, the injected learner's actor first, then the fittest others)"
    ),
    "champion_eval_episodes": (
        "Held-out episodes each challenger and the champion play per generation (>= 0); 0 chooses the champion by "
        "the highest scalar fitness ever seen instead (the paper's rule, an overestimate)"
    ),
    "champion_budget": (
        "Largest fraction of the environment steps the champion's held-out episodes may take, the final "
        "challenge's included, in (0, 1]: a generation challenges the champion only while the held-out steps so far "
        "plus the challenge's expected cost stay within it (1.0: every generation challenges)"
    ),
    "common_random_numbers": (
        "Whether all individuals of a generation play the same start states (the same reset seeds) for their "
        "scalar fitness, so that selection compares policies rather than luck in the start states; False gives each "
        "individual its own start states. Held-out episodes always have seeds of their own"
    ),
    "population_env": (
        "Env the population is evaluated in: an env id, a function returning a new env, or None for copies of the "
        "training env (its first env with its wrappers, SB3's ``Monitor`` left out; envs of a ``SubprocVecEnv`` are "
        "rebuilt from their registered spec). Either way the population sees it through the training env's "
        "observation wrappers (``VecTransposeImage``, ``VecFrameStack``, ...) and ``VecNormalize``'s frozen "
        "statistics, as the learner does (:mod:`sb3_xddpg.common.evaluation.envs`)"
    ),
    "evaluator": (
        'The kind of evaluator the population is evaluated by: ``"in_process"`` (batched rollouts in this '
        'process), ``"processes"`` (local worker processes, :class:`~sb3_xddpg.common.evaluation.ProcessEvaluator`), '
        '``"ray"`` (Ray actors on the cluster ``ray.init`` reaches, local by default; ``pip install sb3-xddpg[ray]``) '
        'or ``"auto"``: worker processes when ``n_eval_workers > 1``, or when it is None on a machine with at least 4 '
        "usable cores, else in-process; with X-DDPG's ``async_generations``, worker processes. All give the same "
        "results. Workers start with a ``learn``'s first generation and stop when it returns"
    ),
    "n_eval_workers": "Number of worker processes / Ray actors (None: one per usable core / cluster CPU)",
    "eval_timeout": (
        "Seconds a generation's evaluation in workers may take from its submission (None: no limit, since a "
        "generation's cost can grow tenfold as policies learn to survive); a worker that has not answered by then is "
        "named in the error and the pool is rebuilt. The in-process evaluator has none"
    ),
}
assert tuple(GA_PARAMETER_DOCS) == GA_ARGUMENTS

_MARKER = re.compile(r"^(?P<indent> *)\.\. GA parameters: (?P<first>\w+) to (?P<last>\w+)$", re.MULTILINE)
_WIDTH = 116  # the docstrings' line length

SomeClass = TypeVar("SomeClass", bound=type)


def ga_parameters(first: str, last: str, indent: str = "") -> str:
    """
    :param first: The first of :data:`~sb3_xddpg.common.checks.GA_ARGUMENTS` to document
    :param last: The last one
    :param indent: What each line starts with
    :return: Their ``:param name: text`` lines, wrapped, continuation lines indented four more spaces
    """
    names = GA_ARGUMENTS[GA_ARGUMENTS.index(first) : GA_ARGUMENTS.index(last) + 1]
    return "\n".join(
        textwrap.fill(
            f":param {name}: {GA_PARAMETER_DOCS[name]}",
            width=_WIDTH,
            initial_indent=indent,
            subsequent_indent=indent + "    ",
            break_on_hyphens=False,
            break_long_words=False,
        )
        for name in names
    )


def with_ga_parameters(cls: SomeClass) -> SomeClass:
    """A class decorator: each ``.. GA parameters: <first> to <last>`` line of its docstring becomes those docs."""
    if cls.__doc__:
        cls.__doc__ = _MARKER.sub(lambda m: ga_parameters(m["first"], m["last"], m["indent"]), cls.__doc__)
    return cls


_PARAMETER = re.compile(r"^:param (\w+):")


def as_special_case_of(general: type) -> Callable[[SomeClass], SomeClass]:
    """
    A class decorator for a special case of ``general`` (AEDDPG of AETD3, XDDPG of XTD3): its own introduction, then
    ``general``'s docstring after its first paragraph, less the ``:param`` entries of the arguments it does not take.

    :param general: The class whose description and parameter docs the special case shares
    :return: The decorator
    """

    def decorate(cls: SomeClass) -> SomeClass:
        taken = set(inspect.signature(cls).parameters)
        _, shared = inspect.cleandoc(general.__doc__ or "").split("\n\n", 1)
        lines, keep, documented = [], True, set()
        for line in shared.splitlines():
            match = _PARAMETER.match(line)
            if match:
                keep = match[1] in taken
                documented.add(match[1])
            elif not line.startswith(" "):  # not a continuation of a parameter's text
                keep = True
            if keep:
                lines.append(line)
        missing = taken - documented
        assert not missing, f"{general.__name__}'s docstring does not document {sorted(missing)} of {cls.__name__}"
        cls.__doc__ = inspect.cleandoc(cls.__doc__ or "") + "\n\n" + "\n".join(lines)
        return cls

    return decorate
