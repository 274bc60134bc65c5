"""Where cases run: in this process, in local worker processes, or on a Dask cluster.

Every executor takes the same :class:`~histloc_cli.batch.case.CaseSpec` list and yields one
:class:`~histloc_cli.batch.case.CaseOutcome` per spec, in completion order (the caller sorts), computed
by :func:`~histloc_cli.batch.case.execute_case` in the worker. A case is a pure function of its spec,
so the metrics are the same whichever executor ran them (only timing differs).

* :class:`SerialExecutor` runs cases one after another in this process (``workers=0``; debugging).
* :class:`LocalExecutor` keeps ``workers`` processes (``spawn``: nothing inherited but the spec) for the
  whole batch, so each imports the stages and loads numba's compiled code once. Each worker limits
  numba and BLAS to ``threads_per_worker`` threads (default 1: the batch is parallel over cases, and
  threads inside each case would only compete for the same cores). A worker that dies (segfault,
  ``os._exit``, out of memory) fails the case it was running, with its exit code, and is replaced; a case
  running past ``case_timeout_s`` is killed and fails as ``timeout``. Workers ignore SIGINT, so Ctrl-C
  reaches only the parent, which then stops them (:meth:`close`).
* :class:`DaskExecutor` submits the same work to an existing ``dask.distributed`` scheduler
  (``tcp://HOST:PORT``). The workers must be able to import histloc and read the scenario's map at the
  same path (a shared file system); start them with ``dask worker ADDR --nthreads 1 --nworkers N`` so
  cases do not share one interpreter's GIL. A worker lost mid-case is retried by Dask, then reported as a
  crashed case.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import socket
import sys
import time
import uuid
from collections import deque
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from multiprocessing.process import BaseProcess
from types import TracebackType
from typing import Any

from histloc_cli.batch.case import (
    CaseFunction,
    CaseOutcome,
    CaseSpec,
    CaseStatus,
    execute_case,
    function_ref,
    resolve_function,
)
from histloc_cli.errors import InputError

#: Environment variables that bound the threads a worker's numba / BLAS / OpenMP may start.
_THREAD_ENV = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def default_workers() -> int:
    """Cores this process may use (``os.sched_getaffinity`` where available)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


class Executor:
    """Runs case specs; use as a context manager so workers are always stopped."""

    description = "executor"

    def run(self, specs: Sequence[CaseSpec]) -> Iterator[CaseOutcome]:
        raise NotImplementedError

    def close(self) -> None:
        """Stop every worker (abandoning running cases). Safe to call twice."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def _worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


class _CaseTimedOut(BaseException):
    """Raised by SIGALRM inside a case run in this process (BaseException: not a case's own error)."""


class SerialExecutor(Executor):
    """Cases one after another in this process.

    ``case_timeout_s`` is honoured here too (issue 11: it was ignored with ``--workers 0``): an interval
    timer (SIGALRM, main thread only) interrupts the case between two Python steps, and it fails as
    ``timeout``. A compiled kernel is not interrupted mid-call, so the case stops at its next return
    to Python (the stages call their kernels in chunks).
    """

    def __init__(self, case_fn: CaseFunction, *, case_timeout_s: float | None = None) -> None:
        if case_timeout_s is not None and case_timeout_s <= 0:
            raise ValueError(f"case_timeout_s must be > 0, got {case_timeout_s}")
        self.case_fn = case_fn
        self.case_timeout_s = case_timeout_s
        self.description = "in-process (serial)"

    def run(self, specs: Sequence[CaseSpec]) -> Iterator[CaseOutcome]:
        for spec in specs:
            yield self._run_one(spec).with_execution(worker=_worker_name())

    def _run_one(self, spec: CaseSpec) -> CaseOutcome:
        import threading

        limit = self.case_timeout_s
        if limit is None or threading.current_thread() is not threading.main_thread():
            return execute_case(self.case_fn, spec)

        def on_alarm(signum: int, frame: Any) -> None:
            del signum, frame
            raise _CaseTimedOut()

        previous = signal.signal(signal.SIGALRM, on_alarm)
        try:
            signal.setitimer(signal.ITIMER_REAL, limit)
            try:
                return execute_case(self.case_fn, spec)
            finally:
                signal.setitimer(signal.ITIMER_REAL, 0)
        except _CaseTimedOut:
            return CaseOutcome(
                spec.scenario_name,
                spec.seed,
                CaseStatus.timeout,
                error=f"the case ran longer than {limit:g} s and was stopped",
                elapsed_s=limit,
            )
        finally:
            signal.signal(signal.SIGALRM, previous)


# ------------------------------------------------------------------------------------ local processes


def _worker_main(conn: Connection, fn_ref: str, env: dict[str, str]) -> None:
    """Body of a local worker process: receive ``(index, spec)``, send ``(index, outcome)``, until None."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent()
    os.environ.update(env)  # before the case function's module (and numba) is imported
    case_fn = resolve_function(fn_ref)
    name = _worker_name()
    conn.send(("ready", name))
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):  # the parent went away
            return
        if msg is None:
            # done: every result was sent. Skip the interpreter's teardown (about 0.25 s with numba and
            # the stages loaded, which close() waited for once per worker)
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(0)
        index, spec = msg
        outcome = execute_case(case_fn, spec).with_execution(worker=name)
        conn.send((index, outcome))


def _die_with_parent() -> None:
    """On Linux, ask the kernel to kill this worker when the parent dies (even by SIGKILL), so a killed
    ``histloc regress`` leaves no worker computing a case nobody will collect."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        pr_set_pdeathsig = 1
        libc.prctl(pr_set_pdeathsig, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):  # pragma: no cover - no prctl
        pass


@dataclass
class _Worker:
    process: BaseProcess
    conn: Connection
    task: tuple[int, CaseSpec] | None = None
    started_s: float = 0.0
    ready: bool = False  # it imported the case function and said so


class LocalExecutor(Executor):
    """A pool of ``workers`` local processes that live for the whole batch."""

    def __init__(
        self,
        case_fn: CaseFunction,
        *,
        workers: int,
        case_timeout_s: float | None = None,
        threads_per_worker: int = 1,
        start_method: str = "spawn",
    ) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        if case_timeout_s is not None and case_timeout_s <= 0:
            raise ValueError(f"case_timeout_s must be > 0, got {case_timeout_s}")
        self.fn_ref = function_ref(case_fn)
        self.workers = workers
        self.case_timeout_s = case_timeout_s
        self.env = dict.fromkeys(_THREAD_ENV, str(threads_per_worker))
        self._ctx: Any = multiprocessing.get_context(start_method)
        self._pool: list[_Worker] = []
        self.description = f"{workers} local worker process{'es' if workers != 1 else ''}"

    def _start_worker(self) -> _Worker:
        parent_conn, child_conn = self._ctx.Pipe(duplex=True)
        process = self._ctx.Process(
            target=_worker_main,
            args=(child_conn, self.fn_ref, self.env),
            name="histloc-batch-worker",
            daemon=True,
        )
        process.start()
        child_conn.close()
        return _Worker(process=process, conn=parent_conn)

    def _replace(self, worker: _Worker) -> None:
        _stop(worker, kill=True)
        self._pool[self._pool.index(worker)] = self._start_worker()

    def run(self, specs: Sequence[CaseSpec]) -> Iterator[CaseOutcome]:
        pending: deque[tuple[int, CaseSpec]] = deque(enumerate(specs))
        while len(self._pool) < min(self.workers, len(specs)):
            self._pool.append(self._start_worker())
        while pending or any(w.task is not None for w in self._pool):
            for worker in self._pool:
                if worker.task is None and pending:
                    worker.task = pending.popleft()
                    worker.started_s = time.monotonic()
                    try:
                        worker.conn.send(worker.task)
                    except (BrokenPipeError, OSError):
                        pass  # its death is noticed below through the sentinel
            busy = [w for w in self._pool if w.task is not None]
            timeout = None
            if self.case_timeout_s is not None:
                now = time.monotonic()
                timeout = max(0.0, min(w.started_s + self.case_timeout_s - now for w in busy))
            handles: list[Any] = [w.conn for w in busy] + [w.process.sentinel for w in busy]
            ready = set(wait(handles, timeout=timeout))
            for worker in busy:
                assert worker.task is not None
                index, spec = worker.task
                if worker.conn in ready:
                    try:
                        got_index, outcome = worker.conn.recv()
                    except (EOFError, OSError):
                        ready.add(worker.process.sentinel)
                    else:
                        if got_index == "ready":
                            worker.ready = True
                            continue
                        if got_index == index:
                            worker.task = None
                            yield outcome
                            continue
                        raise RuntimeError(f"worker answered case {got_index} while running case {index}")
                if worker.process.sentinel in ready:
                    worker.process.join(timeout=1.0)
                    code = worker.process.exitcode
                    why = (
                        f"killed by signal {-code}" if code is not None and code < 0 else f"exit code {code}"
                    )
                    if worker.ready:
                        error = f"the worker process died while running this case ({why})"
                    else:
                        error = (
                            f"the worker process could not start ({why}; its error is printed above); when "
                            "regress is called from a script, guard the call by if __name__ == '__main__'"
                        )
                    worker.task = None
                    self._replace(worker)
                    yield CaseOutcome(
                        spec.scenario_name,
                        spec.seed,
                        CaseStatus.crashed,
                        error=error,
                        detail=f"worker exit: {why}",
                        elapsed_s=time.monotonic() - worker.started_s,
                    )
                elif (
                    self.case_timeout_s is not None
                    and time.monotonic() - worker.started_s >= self.case_timeout_s
                ):
                    worker.task = None
                    self._replace(worker)
                    yield CaseOutcome(
                        spec.scenario_name,
                        spec.seed,
                        CaseStatus.timeout,
                        error=f"the case ran longer than {self.case_timeout_s:g} s and was stopped",
                        elapsed_s=self.case_timeout_s,
                    )

    def close(self) -> None:
        for worker in self._pool:  # ask every idle worker to exit first, so they all exit at once
            if worker.task is None and worker.process.is_alive():
                try:
                    worker.conn.send(None)
                except (BrokenPipeError, OSError):
                    pass
        for worker in self._pool:
            _stop(worker, kill=worker.task is not None, asked=worker.task is None)
        self._pool.clear()


def _stop(worker: _Worker, *, kill: bool, asked: bool = False) -> None:
    """Stop one worker: ask an idle one to exit (unless ``asked`` already), kill a busy (or stuck) one."""
    if not kill and worker.process.is_alive():
        if not asked:
            try:
                worker.conn.send(None)
            except (BrokenPipeError, OSError):
                pass
        worker.process.join(timeout=5.0)
    if worker.process.is_alive():
        worker.process.kill()
        worker.process.join(timeout=5.0)
    worker.conn.close()


# ---------------------------------------------------------------------------------------------- Dask


class DaskExecutor(Executor):
    """Cases as tasks on an existing ``dask.distributed`` cluster."""

    def __init__(self, address: str, *, case_fn: CaseFunction, connect_timeout_s: float = 10.0) -> None:
        if "://" in address and not address.startswith(("tcp://", "tls://", "inproc://")):
            raise InputError(
                f"expected a scheduler address like tcp://HOST:PORT, got {address!r}", field="--scheduler"
            )
        from distributed import Client

        self.case_fn = case_fn
        self.address = address
        try:
            self.client = Client(address, timeout=connect_timeout_s, set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise InputError(
                f"cannot reach the Dask scheduler at {address} within {connect_timeout_s:g} s "
                f"({type(exc).__name__})",
                field="--scheduler",
            ) from None
        self._futures: list[Any] = []
        self.description = f"Dask cluster at {address}"

    def run(self, specs: Sequence[CaseSpec]) -> Iterator[CaseOutcome]:
        from distributed import as_completed

        batch = uuid.uuid4().hex[:8]
        by_future: dict[Any, CaseSpec] = {}
        for index, spec in enumerate(specs):
            future = self.client.submit(
                execute_case,
                self.case_fn,
                spec,
                pure=False,
                key=f"histloc-case-{batch}-{index}-{spec.scenario_name}-{spec.seed}",
            )
            by_future[future] = spec
        self._futures = list(by_future)
        start = time.monotonic()
        for future in as_completed(self._futures, loop=self.client.loop):
            spec = by_future[future]
            try:
                outcome = future.result()
            except Exception as exc:  # KilledWorker, CancelledError, a lost connection
                outcome = CaseOutcome(
                    spec.scenario_name,
                    spec.seed,
                    CaseStatus.crashed,
                    error=f"the Dask task failed: {type(exc).__name__}: {exc}".splitlines()[0],
                    detail=repr(exc),
                    elapsed_s=time.monotonic() - start,
                )
            yield outcome
        self._futures = []

    def close(self) -> None:
        if self._futures:
            self.client.cancel(self._futures)
            self._futures = []
        self.client.close()
