"""
Population evaluation outside the learner's process: in local worker processes (:class:`ProcessEvaluator`) or
as Ray actors on whatever cluster ``ray.init`` reaches (:class:`RayEvaluator`).

Both split the population's ``(individual, episode)`` pairs into rectangular blocks (a range of individuals x a
range of episodes), one per worker. Each worker keeps its environments between generations and evaluates its
block with the same batched rollout as :class:`~sb3_xddpg.common.evaluation.InProcessEvaluator`; parameters go
in and returns, lengths and transitions come back as numpy arrays. Since every episode is reset with its own
seed from the ``seeds`` array, results equal the in-process ones, and the transitions are put back in the
in-process order, so X-DDPG's genetic memory receives the same rows in the same order.

A worker that raises or dies makes :meth:`evaluate` raise :class:`EvaluationWorkerError` naming the worker and
the individual(s) it was evaluating; no fitness is returned for that generation.
"""

import copy
import importlib.util
import multiprocessing as mp
import os
import pickle
import time
import traceback
from abc import abstractmethod
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from typing import Any

import cloudpickle
import numpy as np
import torch as th
from stable_baselines3.td3.policies import Actor

from sb3_xddpg.common.checks import check_float, check_int
from sb3_xddpg.common.evaluation.envs import EnvFactory
from sb3_xddpg.common.evaluation.in_process import InProcessEvaluator, transition_layout, wave_width
from sb3_xddpg.common.evaluation.types import (
    EvaluationRequest,
    IndividualEvaluationError,
    ObservationNormalizer,
    PendingEvaluation,
    PopulationEvaluator,
    PopulationRollout,
    Transitions,
)


def usable_cores() -> int:
    """:return: CPU cores this process may run on (its affinity mask where the OS has one)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def split_population(population_size: int, n_episodes: int, n_blocks: int) -> list[tuple[slice, slice]]:
    """
    Split the ``(population_size, n_episodes)`` grid of episodes into at most ``n_blocks`` rectangles of nearly
    equal size: ranges of whole individuals first (so each block stacks few weights), then ranges of episodes
    when there are more blocks than individuals.

    :param population_size: Number of individuals
    :param n_episodes: Episodes per individual
    :param n_blocks: Number of workers
    :return: ``(individuals, episodes)`` slices, one pair per block, none empty
    """
    n_row_blocks = min(population_size, n_blocks)
    n_col_blocks = max(1, min(n_episodes, n_blocks // n_row_blocks))
    rows = np.array_split(np.arange(population_size), n_row_blocks)
    cols = np.array_split(np.arange(n_episodes), n_col_blocks)
    return [(slice(r[0], r[-1] + 1), slice(c[0], c[-1] + 1)) for r in rows for c in cols]


def _describe(rows: slice, cols: slice) -> str:
    individuals = f"individual {rows.start}" if rows.stop - rows.start == 1 else f"individuals {rows.start}-{rows.stop - 1}"
    return f"{individuals} (episodes {cols.start}-{cols.stop - 1})"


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


@dataclass
class _Failure:
    """A block that produced no result: the worker's name, what it raised (or why it died) and its traceback."""

    index: int
    worker: str
    error: BaseException | str
    died: bool
    trace: str = ""
    timed_out: bool = False


@dataclass
class _Submission:
    """What a worker evaluator needs to put the blocks of a submitted evaluation back together."""

    start: float
    blocks: list[tuple[slice, slice]]
    population_size: int
    n_episodes: int
    collect_transitions: bool


class BlockWorker:
    """
    What runs inside a worker: an :class:`InProcessEvaluator` kept alive between generations.

    :param env_fn: Returns a new environment
    :param actor: Actor with the population's architecture
    :param max_envs: Upper bound on the environments the worker keeps alive at once
    """

    def __init__(self, env_fn: EnvFactory, actor: Actor, max_envs: int) -> None:
        # One worker per core: more torch threads per worker would only compete with the other workers.
        th.set_num_threads(1)
        self.evaluator = InProcessEvaluator(env_fn, actor, max_envs)

    def where(self) -> tuple[str, int]:
        """:return: Host name and process id, to name the worker in errors."""
        return os.uname().nodename, os.getpid()

    def evaluate(
        self,
        population: np.ndarray,
        seeds: np.ndarray,
        normalizer: ObservationNormalizer | None,
        collect_transitions: bool,
        max_episode_steps: int | None,
    ) -> PopulationRollout:
        """
        Evaluate one block (its individuals' rows and their seeds), as :meth:`InProcessEvaluator.evaluate`.

        :param population: The block's parameter rows
        :param seeds: Their episodes' reset seeds
        :param normalizer: The learner's frozen observation statistics, or None
        :param collect_transitions: Whether to record the transitions
        :param max_episode_steps: Steps after which an episode is cut (None: no limit)
        :return: The block's rollout
        :raises Exception: what the evaluation raised, made sendable (:func:`_sendable`): a worker process sends it
            with pickle, a Ray actor with cloudpickle, by value, to be unpickled in the learner's process
        """
        try:
            return self.evaluator.evaluate(
                th.from_numpy(population), seeds, normalizer, collect_transitions, max_episode_steps
            )
        except Exception as error:
            sendable = _sendable(error)
            if sendable is error:
                raise
            raise sendable from error

    def close(self) -> None:
        self.evaluator.close()


class BlockParallelEvaluator(PopulationEvaluator):
    """
    The work shared by the process and Ray evaluators: split the population into blocks, hand block ``w`` to
    worker ``w``, report failures by individual and worker, and merge the blocks into one result equal to the
    in-process one (returns, lengths, and transitions in the same order).

    :param env_fn: Returns a new environment (must be picklable by cloudpickle: an env id lambda, a function)
    :param actor: Actor with the population's architecture
    :param n_workers: Number of workers
    :param max_envs: Upper bound on the environments alive at once in each worker
    :param timeout: Seconds an evaluation may take from its submission (None: no limit); a worker that has not
        answered by then is named in an :class:`EvaluationWorkerError` and replaced
    """

    def __init__(
        self, env_fn: EnvFactory, actor: Actor, n_workers: int, max_envs: int = 128, timeout: float | None = None
    ) -> None:
        check_int("n_workers", n_workers, low=1)
        check_int("max_envs", max_envs, low=1)
        if timeout is not None:
            check_float("timeout (or None: no limit)", timeout, low=0.0, low_open=True)  # 0: every evaluation times out
        self.timeout = timeout
        self._deadline: float | None = None
        self.env_fn = env_fn
        # A CPU copy, so that a learner on a GPU sends no CUDA tensors to the workers.
        self.actor = copy.deepcopy(actor).to("cpu")
        self.n_workers = n_workers
        self.max_envs = max_envs

    @abstractmethod
    def _send(self, tasks: list[tuple[np.ndarray, np.ndarray]], options: tuple[Any, ...]) -> None:
        """
        Hand block ``w`` to worker ``w`` without waiting.

        :param tasks: For block ``w``: the parameter rows of its individuals and their seeds
        :param options: The rest of :meth:`BlockWorker.evaluate`'s arguments (normalizer, collect_transitions,
            max_episode_steps), the same for every block
        """

    def _abandon(self) -> None:
        """Forget an evaluation that was interrupted, so that none of its answers reaches a later one."""

    @abstractmethod
    def _blocks_ready(self) -> bool:
        """:return: Whether every worker of the sent blocks has answered (or died)."""

    @abstractmethod
    def _receive(self) -> list[PopulationRollout | _Failure]:
        """:return: For each sent block, its result or its failure (waits for them)."""

    def _submit(self, request: EvaluationRequest) -> PendingEvaluation:
        start = time.perf_counter()
        seeds, collect_transitions = request.seeds, request.collect_transitions
        population_size, n_episodes = seeds.shape
        params = request.population.detach().to("cpu", th.float32).numpy()
        blocks = split_population(population_size, n_episodes, self.n_workers)
        tasks = [(params[rows], np.ascontiguousarray(seeds[rows, cols])) for rows, cols in blocks]
        try:
            self._send(tasks, (request.normalizer, collect_transitions, request.max_episode_steps))
        except BaseException:
            self._abandon()
            raise
        # From the moment the workers have their blocks: starting a pool (imports, envs) does not count.
        self._deadline = None if self.timeout is None else time.perf_counter() + self.timeout
        return PendingEvaluation(self, context=_Submission(start, blocks, population_size, n_episodes, collect_transitions))

    def _ready(self, pending: PendingEvaluation) -> bool:
        return self._blocks_ready()

    def _result(self, pending: PendingEvaluation) -> PopulationRollout:
        submission: _Submission = pending.context
        try:
            outcomes = self._receive()
        except BaseException:
            # Interrupted (Ctrl-C, a signal, a timeout): the workers may still answer this evaluation, and a later
            # one would read those answers as its own. Drop them with the workers.
            self._abandon()
            raise
        blocks = submission.blocks
        failures = [(block, o) for block, o in zip(blocks, outcomes, strict=True) if isinstance(o, _Failure)]
        if failures:
            messages, individuals = [], []
            for (rows, cols), failure in failures:
                message, rows_concerned = self._describe_failure(failure, rows, cols)
                messages.append(message)
                individuals.extend(rows_concerned)
            raise EvaluationWorkerError(
                "Population evaluation failed, no fitness was assigned: " + "; ".join(messages),
                [f.index for _, f in failures],
                sorted(set(individuals)),
            )
        rollouts = [o for o in outcomes if isinstance(o, PopulationRollout)]
        shape = (submission.population_size, submission.n_episodes)
        returns = np.empty(shape, dtype=np.float64)
        lengths = np.empty(shape, dtype=np.int64)
        for (rows, cols), rollout in zip(blocks, rollouts, strict=True):
            returns[rows, cols] = rollout.returns
            lengths[rows, cols] = rollout.lengths
        transitions = self._merge_transitions(blocks, rollouts, *shape) if submission.collect_transitions else None
        n_cut = sum(rollout.n_cut for rollout in rollouts)
        return PopulationRollout(returns, lengths, transitions, time.perf_counter() - submission.start, n_cut)

    @staticmethod
    def _describe_failure(failure: _Failure, rows: slice, cols: slice) -> tuple[str, list[int]]:
        """:return: The message naming the worker and the individual(s), and the rows concerned."""
        error = failure.error
        if isinstance(error, IndividualEvaluationError):
            # The environment of one known episode raised: name exactly that individual.
            individual = rows.start + error.individual
            message = (
                f"{failure.worker} raised while evaluating individual {individual} "
                f"(episode reset with seed {error.seed}): {_describe_error(error.error)}"
            )
            concerned = [individual]
        else:
            detail = error if isinstance(error, str) else _describe_error(error)
            what = "timed out" if failure.timed_out else "died" if failure.died else "raised"
            message = f"{failure.worker} {what} while evaluating {_describe(rows, cols)}: {detail}"
            concerned = list(range(rows.start, rows.stop))
        if failure.trace:
            message += f"\n--- traceback in {failure.worker} ---\n{failure.trace}"
        return message, concerned

    def _merge_transitions(
        self, blocks: list[tuple[slice, slice]], rollouts: list[PopulationRollout], population_size: int, n_episodes: int
    ) -> Transitions:
        """Concatenate the blocks' transitions and sort them into the order InProcessEvaluator emits them in."""
        individuals, episodes, steps = [], [], []
        for (rows, cols), rollout in zip(blocks, rollouts, strict=True):
            episode, step = transition_layout(rollout.lengths, self.max_envs)
            assert rollout.transitions is not None
            individuals.append(rollout.transitions.individuals + rows.start)
            episodes.append(episode + cols.start)
            steps.append(step)
        merged = Transitions.concatenate([r.transitions for r in rollouts if r.transitions is not None])
        merged.individuals = np.concatenate(individuals)
        episode, step = np.concatenate(episodes), np.concatenate(steps)
        # In process the rows come wave by wave, then step by step, then by individual and episode.
        wave = episode // wave_width(population_size, n_episodes, self.max_envs)
        order = np.lexsort((episode, merged.individuals, step, wave))
        return merged.take(order)


class RemoteError(RuntimeError):
    """
    What a worker raised, as its type's name and its message, when the error cannot travel back as it is.

    An error travels back pickled by pickle, which finds classes by their names; a class the worker got by value
    (one of ``__main__``, or of a function's body, sent with the env by cloudpickle) has no name there. Pickled
    by value instead, it would overwrite the user's own class when unpickled in the learner's process.

    :param description: The error's type's name and its message (``"ValueError: boom"``)
    """

    def __init__(self, description: str) -> None:
        super().__init__(description)


def _describe_error(error: BaseException) -> str:
    """
    :param error: An error, or the :class:`RemoteError` that stands for one
    :return: ``"ValueError: boom"`` for ``ValueError("boom")``: the error's type's name and its message
    """
    return str(error) if isinstance(error, RemoteError) else f"{type(error).__name__}: {error}"


def _round_trips(error: BaseException) -> bool:
    """
    :param error: What a worker raised
    :return: Whether pickle, which pickles classes by name only, can send ``error`` and read it back
    """
    try:
        pickle.loads(pickle.dumps(error))
    except Exception:
        return False
    return True


def _sendable(error: BaseException) -> BaseException:
    """
    :param error: What a worker raised
    :return: ``error`` itself if it travels back by pickle as it is; else an
        :class:`~sb3_xddpg.common.evaluation.IndividualEvaluationError` of the same individual and seed around
        a :class:`RemoteError` of the env's error; else a :class:`RemoteError` of ``error``. Never something that
        would have to be pickled by value (see :class:`RemoteError`): a worker must always be able to answer,
        and the learner's process never unpickles a class by value
    """
    if _round_trips(error):
        return error
    if isinstance(error, IndividualEvaluationError):
        inner = error.error if _round_trips(error.error) else RemoteError(_describe_error(error.error))
        wrapped = IndividualEvaluationError(error.individual, error.seed, inner)
        if _round_trips(wrapped):
            return wrapped
    return RemoteError(_describe_error(error))


def _process_worker(remote: Connection, parent_remote: Connection, payload: bytes) -> None:
    """Main loop of a worker process: build a BlockWorker, then answer ("evaluate", task) until ("close", None)."""
    parent_remote.close()
    worker = None
    try:
        worker = BlockWorker(*cloudpickle.loads(payload))
        remote.send(("ready", worker.where()))
        while True:
            command, data = remote.recv()
            if command == "close":
                break
            try:
                remote.send(("ok", worker.evaluate(*data)))
            except Exception as error:
                remote.send(("error", (_sendable(error), traceback.format_exc())))
    except (EOFError, KeyboardInterrupt, BrokenPipeError):
        pass  # the parent went away: nobody to answer
    except Exception as error:
        remote.send(("error", (_sendable(error), traceback.format_exc())))
    finally:
        if worker is not None:
            worker.close()
        remote.close()


class ProcessEvaluator(BlockParallelEvaluator):
    """
    Evaluates the population in ``n_workers`` local worker processes, each stepping its block of episodes with
    one batched forward pass per step. Workers start on the first :meth:`evaluate` and keep their environments
    until :meth:`close`; after a worker died, the pool is closed and the next :meth:`evaluate` starts a new one.

    :param env_fn: Returns a new environment (cloudpickled to the workers)
    :param actor: Actor with the population's architecture
    :param n_workers: Number of worker processes (None: one per usable core)
    :param max_envs: Upper bound on the environments alive at once in each worker
    :param start_method: multiprocessing start method (None: ``forkserver`` where available, else ``spawn``,
        as SB3's SubprocVecEnv; ``fork`` is unsafe once torch has started its threads)
    :param timeout: Seconds an evaluation may take from its submission (None: no limit)
    """

    def __init__(
        self,
        env_fn: EnvFactory,
        actor: Actor,
        n_workers: int | None = None,
        max_envs: int = 128,
        start_method: str | None = None,
        timeout: float | None = None,
    ) -> None:
        super().__init__(env_fn, actor, usable_cores() if n_workers is None else n_workers, max_envs, timeout)
        if start_method is None:
            start_method = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
        self.start_method = start_method
        self.processes: list[Any] = []
        self.remotes: list[Connection] = []
        # Workers that received a block of the running evaluation, and those that could not receive theirs.
        self.sent: list[int] = []
        self.early: dict[int, tuple[str, Any]] = {}

    def _name(self, worker: int) -> str:
        return f"worker {worker} (pid {self.processes[worker].pid})"

    def _start(self) -> None:
        context: Any = mp.get_context(self.start_method)  # typeshed's BaseContext lacks Process and Pipe
        payload = cloudpickle.dumps((self.env_fn, self.actor, self.max_envs))
        for _ in range(self.n_workers):
            remote, work_remote = context.Pipe()
            process = context.Process(target=_process_worker, args=(work_remote, remote, payload), daemon=True)
            process.start()
            work_remote.close()
            self.processes.append(process)
            self.remotes.append(remote)
        answers = self._collect(list(range(self.n_workers)))
        failed = {w: answer for w, answer in answers.items() if answer[0] != "ready"}
        if failed:
            details = "; ".join(
                f"{self._name(w)}: {data[0] if kind == 'error' else kind + ', ' + data}" for w, (kind, data) in failed.items()
            )
            self.close()
            raise EvaluationWorkerError(f"Evaluation workers failed to start: {details}", sorted(failed), [])

    def _collect(self, workers: list[int], deadline: float | None = None) -> dict[int, tuple[str, Any]]:
        """
        Wait for one message from each of ``workers``; a worker that exits without answering gives
        ``("died", "exit code N")``, one still silent at ``deadline`` (a ``time.perf_counter()`` value)
        ``("timeout", seconds)``.
        """
        answers: dict[int, tuple[str, Any]] = {}
        pending = set(workers)
        while pending:
            left = None if deadline is None else deadline - time.perf_counter()
            if left is not None and left <= 0:
                answers.update({w: ("timeout", self.timeout) for w in pending})
                break
            wait([self.remotes[w] for w in pending] + [self.processes[w].sentinel for w in pending], timeout=left)
            for w in list(pending):
                remote, process = self.remotes[w], self.processes[w]
                try:
                    if remote.poll():
                        answers[w] = remote.recv()
                    elif process.is_alive():
                        continue
                    else:
                        raise EOFError
                except (EOFError, OSError):
                    process.join(timeout=1.0)
                    answers[w] = ("died", f"exit code {process.exitcode}")
                pending.discard(w)
        return answers

    def _send(self, tasks: list[tuple[np.ndarray, np.ndarray]], options: tuple[Any, ...]) -> None:
        if not self.processes:
            self._start()
        self.sent, self.early = [], {}
        for w, (params, seeds) in enumerate(tasks):
            try:
                self.remotes[w].send(("evaluate", (params, seeds, *options)))
                self.sent.append(w)
            except (BrokenPipeError, OSError):
                self.processes[w].join(timeout=1.0)
                self.early[w] = ("died", f"exit code {self.processes[w].exitcode}")

    def _blocks_ready(self) -> bool:
        return all(self.remotes[w].poll() or not self.processes[w].is_alive() for w in self.sent)

    def _receive(self) -> list[PopulationRollout | _Failure]:
        answers = {**self._collect(self.sent, self._deadline), **self.early}
        outcomes: list[PopulationRollout | _Failure] = []
        for w in sorted(answers):
            kind, data = answers[w]
            if kind == "ok":
                outcomes.append(data)
            elif kind == "error":
                outcomes.append(_Failure(w, self._name(w), data[0], died=False, trace=data[1]))
            elif kind == "timeout":
                message = f"no answer {data:g} s after the submission (the evaluator's timeout)"
                outcomes.append(_Failure(w, self._name(w), message, died=True, timed_out=True))
            else:
                outcomes.append(_Failure(w, self._name(w), data, died=True))
        if any(isinstance(o, _Failure) and o.timed_out for o in outcomes):
            self._abandon()  # a hung worker would not read a "close"
        elif any(isinstance(o, _Failure) and o.died for o in outcomes):
            # The pool lost a worker: close it whole and start a new one on the next evaluation.
            self.close()
        return outcomes

    def _abandon(self) -> None:
        # Busy workers would only read a "close" once done: stop them now; the next evaluation starts a new pool.
        for process in self.processes:
            process.terminate()
        for process in self.processes:
            process.join(timeout=5.0)
        for remote in self.remotes:
            remote.close()
        self.processes, self.remotes = [], []

    def close(self) -> None:
        for remote in self.remotes:
            try:
                remote.send(("close", None))
            except (BrokenPipeError, OSError):
                pass
        for process in self.processes:
            process.join(timeout=5.0)
            if process.is_alive():
                process.terminate()
                process.join(timeout=1.0)
        for remote in self.remotes:
            remote.close()
        self.processes, self.remotes = [], []
        self._drop_running()  # an evaluation still running is dropped with its workers


def ray_is_installed() -> bool:
    """:return: Whether Ray can be imported (``pip install sb3-xddpg[ray]``)."""
    return importlib.util.find_spec("ray") is not None


class RayEvaluator(BlockParallelEvaluator):
    """
    Evaluates the population as ``n_workers`` Ray actors (one CPU each), on the cluster this process is
    connected to: the one of an earlier ``ray.init(address=...)``, else ``ray.init(address=address)`` (None:
    ``RAY_ADDRESS`` if set, otherwise a new local cluster, which :meth:`close` shuts down again). Every node
    needs sb3-xddpg and the environment's packages installed. Actors keep their environments between
    generations; an actor that died is replaced on the next :meth:`evaluate`.

    :param env_fn: Returns a new environment (cloudpickled by Ray)
    :param actor: Actor with the population's architecture
    :param n_workers: Number of Ray actors (None: one per CPU of the cluster)
    :param max_envs: Upper bound on the environments alive at once in each actor
    :param address: Passed to ``ray.init`` when Ray is not initialized yet
    :param timeout: Seconds an evaluation may take from its submission (None: no limit)
    """

    def __init__(
        self,
        env_fn: EnvFactory,
        actor: Actor,
        n_workers: int | None = None,
        max_envs: int = 128,
        address: str | None = None,
        timeout: float | None = None,
    ) -> None:
        if not ray_is_installed():
            raise ImportError("evaluator='ray' needs Ray: pip install sb3-xddpg[ray]")
        import ray

        self.started_ray = not ray.is_initialized()
        if self.started_ray:
            ray.init(address=address, include_dashboard=False, log_to_driver=False)
        if n_workers is None:
            n_workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        super().__init__(env_fn, actor, n_workers, max_envs, timeout)
        self.remote_class = ray.remote(num_cpus=1)(BlockWorker)
        self.workers: list[Any] = [None] * n_workers
        self.names = [f"Ray worker {w}" for w in range(n_workers)]
        self.refs: list[Any] = []  # results of the running evaluation, one per block

    def _ensure_workers(self) -> None:
        import ray

        missing = [w for w, worker in enumerate(self.workers) if worker is None]
        if not missing:
            return
        for w in missing:
            self.workers[w] = self.remote_class.remote(self.env_fn, self.actor, self.max_envs)
        places = ray.get([self.workers[w].where.remote() for w in missing])
        for w, (host, pid) in zip(missing, places, strict=True):
            self.names[w] = f"Ray worker {w} (pid {pid} on {host})"

    def _send(self, tasks: list[tuple[np.ndarray, np.ndarray]], options: tuple[Any, ...]) -> None:
        self._ensure_workers()
        self.refs = [self.workers[w].evaluate.remote(params, seeds, *options) for w, (params, seeds) in enumerate(tasks)]

    def _blocks_ready(self) -> bool:
        import ray

        done, _ = ray.wait(self.refs, num_returns=len(self.refs), timeout=0)
        return len(done) == len(self.refs)

    def _receive(self) -> list[PopulationRollout | _Failure]:
        import ray
        from ray.exceptions import GetTimeoutError, RayActorError, RayTaskError

        outcomes: list[PopulationRollout | _Failure] = []
        for w, ref in enumerate(self.refs):
            left = None if self._deadline is None else max(0.0, self._deadline - time.perf_counter())
            try:
                outcomes.append(ray.get(ref, timeout=left))
            except GetTimeoutError:
                message = f"no answer {self.timeout:g} s after the submission (the evaluator's timeout)"
                outcomes.append(_Failure(w, self.names[w], message, died=True, timed_out=True))
                ray.kill(self.workers[w])
                self.workers[w] = None  # replaced on the next evaluation
            except RayActorError as error:
                outcomes.append(_Failure(w, self.names[w], f"{type(error).__name__}: {error}", died=True))
                self.workers[w] = None  # replaced on the next evaluation
            except RayTaskError as error:
                cause = error.cause if isinstance(error.cause, BaseException) else str(error)
                outcomes.append(_Failure(w, self.names[w], cause, died=False, trace=str(error)))
        self.refs = []
        return outcomes

    def close(self) -> None:
        import ray

        if ray.is_initialized():
            for worker in self.workers:
                if worker is not None:
                    ray.kill(worker)
            if self.started_ray:
                ray.shutdown()
        self.workers = [None] * self.n_workers
        self.refs = []
        self._drop_running()  # an evaluation still running is dropped with its workers
