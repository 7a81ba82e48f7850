"""What a worker's failure says: the error it sends back, a failed block's record, and the error the learner raises."""

import pickle
from dataclasses import dataclass

from sb3_xddpg.common.evaluation.types import IndividualEvaluationError


class EvaluationWorkerError(RuntimeError):
    """
    A worker raised or died while evaluating part of the population; the generation has no valid fitness.

    :param message: What happened, naming the worker(s) and individual(s)
    :param workers: Index of each failed worker
    :param individuals: Rows of the population whose evaluation failed
    """

    def __init__(self, message: str, workers: list[int], individuals: list[int]) -> None:
        super().__init__(message)
        self.workers = workers
        self.individuals = individuals


class RemoteError(RuntimeError):
    """
    What a worker raised, as its type's name and message, when the error cannot travel back by pickle by name.

    :param description: The error's type's name and its message (``"ValueError: boom"``)
    """

    def __init__(self, description: str) -> None:
        super().__init__(description)


@dataclass
class BlockFailure:
    """:param index: The worker's index
    :param worker: The worker's name, as messages give it
    :param error: What it raised, or why it died
    :param died: Whether the worker died (or was given up on) rather than raised
    :param trace: The traceback in the worker, if it sent one
    :param timed_out: Whether it was given up on at the evaluator's timeout
    """

    index: int
    worker: str
    error: BaseException | str
    died: bool
    trace: str = ""
    timed_out: bool = False


def describe_error(error: BaseException) -> str:
    """:param error: An error, or the :class:`RemoteError` that stands for one
    :return: ``"ValueError: boom"`` for ``ValueError("boom")``: the error's type's name and its message
    """
    return str(error) if isinstance(error, RemoteError) else f"{type(error).__name__}: {error}"


def _round_trips(error: BaseException) -> bool:
    """:return: Whether pickle, which pickles classes by name only, can send ``error`` and read it back"""
    try:
        pickle.loads(pickle.dumps(error))
    except Exception:
        return False
    return True


def sendable_error(error: BaseException) -> BaseException:
    """:param error: What a worker raised
    :return: ``error`` if it travels back by pickle as it is; else an ``IndividualEvaluationError`` around a
        :class:`RemoteError` of the env's error; else a :class:`RemoteError` (never something pickled by value)
    """
    if _round_trips(error):
        return error
    if isinstance(error, IndividualEvaluationError):
        inner = error.error if _round_trips(error.error) else RemoteError(describe_error(error.error))
        wrapped = IndividualEvaluationError(error.individual, error.seed, inner)
        if _round_trips(wrapped):
            return wrapped
    return RemoteError(describe_error(error))


def _describe_block(rows: slice, cols: slice) -> str:
    """:return: A block's individuals and episodes as words: ``"individuals 2-3 (episodes 0-4)"``"""
    individuals = f"individual {rows.start}" if rows.stop - rows.start == 1 else f"individuals {rows.start}-{rows.stop - 1}"
    return f"{individuals} (episodes {cols.start}-{cols.stop - 1})"


def describe_failure(failure: BlockFailure, rows: slice, cols: slice) -> tuple[str, list[int]]:
    """:param failure: A block's failure
    :param rows: The block's individuals
    :param cols: The block's episodes
    :return: The message naming the worker and the individual(s), and the rows concerned
    """
    error = failure.error
    if isinstance(error, IndividualEvaluationError):
        # The environment of one known episode raised: name exactly that individual.
        individual = rows.start + error.individual
        message = (
            f"{failure.worker} raised while evaluating individual {individual} "
            f"(episode reset with seed {error.seed}): {describe_error(error.error)}"
        )
        concerned = [individual]
    else:
        detail = error if isinstance(error, str) else describe_error(error)
        what = "timed out" if failure.timed_out else "died" if failure.died else "raised"
        message = f"{failure.worker} {what} while evaluating {_describe_block(rows, cols)}: {detail}"
        concerned = list(range(rows.start, rows.stop))
    if failure.trace:
        message += f"\n--- traceback in {failure.worker} ---\n{failure.trace}"
    return message, concerned


def evaluation_failed(failures: list[tuple[tuple[slice, slice], BlockFailure]]) -> EvaluationWorkerError:
    """:param failures: Each failed block (its individuals and episodes) with its failure, in the blocks' order
    :return: The error naming every failed worker and the individuals concerned
    """
    messages, individuals = [], []
    for (rows, cols), failure in failures:
        message, rows_concerned = describe_failure(failure, rows, cols)
        messages.append(message)
        individuals.extend(rows_concerned)
    return EvaluationWorkerError(
        "Population evaluation failed, no fitness was assigned: " + "; ".join(messages),
        [f.index for _, f in failures],
        sorted(set(individuals)),
    )
