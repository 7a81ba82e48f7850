"""Where a population can be evaluated: the evaluator kinds, the whole ``"auto"`` rule, and the factory."""

from stable_baselines3.td3.policies import Actor

from sb3_xddpg.common.checks import check_choice, check_float, check_int
from sb3_xddpg.common.evaluation.envs import EnvFactory
from sb3_xddpg.common.evaluation.in_process import InProcessEvaluator
from sb3_xddpg.common.evaluation.types import PopulationEvaluator
from sb3_xddpg.common.evaluation.workers import ProcessEvaluator, RayEvaluator, ray_is_installed, usable_cores

# Where a population can be evaluated: "in_process" (batched rollouts in the learner's process), "processes"
# (local worker processes), "ray" (Ray actors on the cluster ray.init reaches); "auto" picks one, see
# resolve_evaluator.
EVALUATOR_KINDS = ("auto", "in_process", "processes", "ray")

# "auto" uses worker processes from this many usable cores on. Measured (docs/performance.md): with 2 cores, two
# workers barely beat the in-process evaluator once the learner, the explorers and the pipe traffic are counted,
# and a worker pool costs a process start and a second copy of every environment.
AUTO_PROCESSES_MIN_CORES = 4


def check_evaluator_args(evaluator: str, n_eval_workers: int | None, eval_timeout: float | None = None) -> None:
    """
    :param evaluator: One of :data:`EVALUATOR_KINDS`
    :param n_eval_workers: Number of workers, or None
    :param eval_timeout: Seconds a worker evaluation may take (> 0), or None: no limit
    :raises ValueError: naming the offending parameter and the allowed values
    :raises ImportError: for ``evaluator="ray"`` when Ray is not installed
    """
    check_choice("evaluator", evaluator, EVALUATOR_KINDS)
    if n_eval_workers is not None:
        check_int("n_eval_workers (or None: one per CPU core)", n_eval_workers, low=1)
    if eval_timeout is not None:
        check_float("eval_timeout (or None: no limit)", eval_timeout, low=0.0, low_open=True)  # 0: all time out
    if evaluator == "ray":
        if not ray_is_installed():
            raise ImportError("evaluator='ray' needs Ray: pip install sb3-xddpg[ray]")


def resolve_evaluator(evaluator: str, n_eval_workers: int | None, async_generations: bool = False) -> tuple[str, int | None]:
    """
    The whole ``"auto"`` rule (docs/performance.md says why); other kinds are returned unchanged.

    :param evaluator: One of :data:`EVALUATOR_KINDS`
    :param n_eval_workers: Number of workers, or None
    :param async_generations: Whether the evaluations run while the learner trains (X-DDPG's ``async_generations``)
    :return: The concrete kind and the number of workers (None: the evaluator's default)
    """
    if evaluator != "auto":
        return evaluator, n_eval_workers
    if async_generations:
        return "processes", n_eval_workers or max(1, usable_cores() - 1)
    if n_eval_workers is not None:
        return ("processes" if n_eval_workers > 1 else "in_process"), n_eval_workers
    return ("processes" if usable_cores() >= AUTO_PROCESSES_MIN_CORES else "in_process"), None


def make_evaluator(
    evaluator: str,
    env_fn: EnvFactory,
    actor: Actor,
    n_eval_workers: int | None = None,
    eval_timeout: float | None = None,
    async_generations: bool = False,
) -> PopulationEvaluator:
    """
    :param evaluator: One of :data:`EVALUATOR_KINDS` (``"auto"``: see :func:`resolve_evaluator`)
    :param env_fn: Returns a new environment (picklable by cloudpickle for ``"processes"`` and ``"ray"``)
    :param actor: Actor with the population's architecture
    :param n_eval_workers: Number of worker processes / Ray actors (None: one per usable core / cluster CPU)
    :param eval_timeout: Seconds a worker evaluation may take (None: no limit; the in-process evaluator has none)
    :param async_generations: Whether the evaluations run while the learner trains (see :func:`resolve_evaluator`)
    :return: The population evaluator
    """
    check_evaluator_args(evaluator, n_eval_workers, eval_timeout)
    kind, n_workers = resolve_evaluator(evaluator, n_eval_workers, async_generations)
    if kind == "in_process":
        return InProcessEvaluator(env_fn, actor)
    if kind == "processes":
        return ProcessEvaluator(env_fn, actor, n_workers, timeout=eval_timeout)
    return RayEvaluator(env_fn, actor, n_workers, timeout=eval_timeout)
