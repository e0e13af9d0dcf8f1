"""Where the cases run: in this process, a local process pool (default), or a Dask cluster.

Every executor runs the same pure function, :func:`rgocp.campaign.case.run_case`, on the same
inputs, and yields each row as it finishes (in any order): the table sorts them, so the results
do not depend on the executor. The base scenario and the options go to each worker once (the
pool's initializer; Dask's ``scatter`` to every worker), and each case sends only its overrides.

- :class:`SerialExecutor`: one process, the caller's (``--workers 1``).
- :class:`PoolExecutor`: ``concurrent.futures.ProcessPoolExecutor``, one process per core by
  default. Workers are forked from a server process that has already imported the scenario,
  reachability and OCP modules (``forkserver`` with preload, where the platform has it;
  ``spawn`` otherwise), so starting one costs milliseconds and no worker inherits the caller's
  threads. BLAS is held to one thread in the workers (``*_NUM_THREADS=1`` set in this process's
  environment if unset, before the first worker starts): one process per core already uses
  every core, and the problems are too small for threaded BLAS to help.
- :class:`DaskExecutor`: ``dask.distributed``: ``local:W`` starts a ``LocalCluster`` of W
  single-threaded worker processes; ``tcp://HOST:PORT`` connects to a running scheduler, whose
  workers must have rgocp installed. Dask is imported only here, and only for these; an
  unreachable address is an :class:`~rgocp.errors.InvalidInputError` before any case runs.

At most ``2 W`` cases are in flight at once, so a campaign of any size uses bounded memory.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import multiprocessing.connection
import os
import re
import threading
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

from ..errors import InvalidInputError, SolverError, SolverNotAvailableError
from .case import CaseOptions, run_case, warm_up
from .grid import Case

__all__ = [
    "DaskExecutor",
    "Executor",
    "PoolExecutor",
    "SerialExecutor",
    "make_executor",
    "parse_scheduler",
]

#: Seconds to wait for a Dask scheduler before calling it unreachable.
CONNECT_TIMEOUT = 5.0

_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
#: Imported once by the pool's fork server, so that workers start with them loaded.
_PRELOAD = ["rgocp.campaign.case", "rgocp.scenario", "rgocp.ocp", "rgocp.verify"]


class Executor:
    """Runs cases and yields their rows as they finish; a context manager."""

    name = "executor"
    workers = 1

    def start(self, base: Mapping[str, Any], options: CaseOptions) -> None:
        """Start the workers and warm them up (:func:`~rgocp.campaign.case.warm_up`) once."""

    def run(
        self, base: Mapping[str, Any], cases: Sequence[Case], options: CaseOptions
    ) -> Iterator[dict[str, Any]]:
        raise NotImplementedError

    def close(self) -> None:
        """Release the workers."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class SerialExecutor(Executor):
    """Every case in this process, in order."""

    name = "serial"

    def __init__(self) -> None:
        self._warm = False

    def start(self, base: Mapping[str, Any], options: CaseOptions) -> None:
        if not self._warm:
            warm_up(base)
            self._warm = True

    def run(
        self, base: Mapping[str, Any], cases: Sequence[Case], options: CaseOptions
    ) -> Iterator[dict[str, Any]]:
        for case in cases:
            yield run_case(base, case, options)


# The pool worker's copy of the campaign, set once by the initializer.
_WORKER: dict[str, Any] = {}


def _initialise(base: Mapping[str, Any], options: CaseOptions) -> None:
    for name in _THREAD_VARIABLES:  # effective when numpy is not loaded yet (spawn)
        os.environ.setdefault(name, "1")
    _WORKER["base"], _WORKER["options"] = base, options
    parent = multiprocessing.parent_process()
    if parent is not None:
        threading.Thread(target=_exit_with, args=(parent.sentinel,), daemon=True).start()
    warm_up(base)


def _ready() -> int:
    return os.getpid()


def _exit_with(sentinel: int) -> None:
    """End this worker when the campaign's process dies (killed): no orphan keeps solving."""
    multiprocessing.connection.wait([sentinel])
    os._exit(1)


def _pool_case(case: Case) -> dict[str, Any]:
    return run_case(_WORKER["base"], case, _WORKER["options"])


class PoolExecutor(Executor):
    """A local process pool of ``workers`` processes (default: one per core)."""

    def __init__(self, workers: int | None = None) -> None:
        if workers is None:
            workers = os.cpu_count() or 1
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise InvalidInputError(
                f"Expected `--workers` to be a positive integer, got {workers!r}."
            )
        self.workers = workers
        self.name = f"pool:{workers}"
        self._pool: cf.ProcessPoolExecutor | None = None
        self._campaign: tuple[Mapping[str, Any], CaseOptions] | None = None

    def _context(self) -> Any:
        for name in _THREAD_VARIABLES:
            os.environ.setdefault(name, "1")
        if "forkserver" in multiprocessing.get_all_start_methods():
            context = multiprocessing.get_context("forkserver")
            context.set_forkserver_preload(_PRELOAD)
            return context
        return multiprocessing.get_context("spawn")

    def start(self, base: Mapping[str, Any], options: CaseOptions) -> None:
        """Start every worker (each imports, warms up and holds the base scenario)."""
        if self._pool is not None:
            if self._campaign != (base, options):
                raise InvalidInputError("Expected one pool per campaign: close it first.")
            return
        self._pool = cf.ProcessPoolExecutor(
            self.workers, self._context(), initializer=_initialise, initargs=(base, options)
        )
        self._campaign = (base, options)
        # As many trivial tasks as workers: none is idle yet, so each starts one process.
        for future in [self._pool.submit(_ready) for _ in range(self.workers)]:
            future.result()

    def run(
        self, base: Mapping[str, Any], cases: Sequence[Case], options: CaseOptions
    ) -> Iterator[dict[str, Any]]:
        self.start(base, options)
        assert self._pool is not None
        pending: set[cf.Future[dict[str, Any]]] = set()
        queue = iter(cases)
        try:
            while True:
                for case in queue:
                    pending.add(self._pool.submit(_pool_case, case))
                    if len(pending) >= 2 * self.workers:
                        break
                if not pending:
                    return
                done, pending = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
                for future in done:
                    yield future.result()
        except cf.process.BrokenProcessPool as exc:
            raise SolverError(
                "a worker process of the pool died (out of memory or killed?); the rows written "
                "so far are kept: rerun the same command to resume."
            ) from exc
        finally:
            for future in pending:
                future.cancel()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class DaskExecutor(Executor):
    """Cases on a Dask cluster: ``("local", W)`` starts one here, ``("tcp", address)`` connects."""

    def __init__(self, kind: str, value: Any, connect_timeout: float = CONNECT_TIMEOUT) -> None:
        try:
            import dask.distributed as dd
        except ImportError as exc:
            raise SolverNotAvailableError(
                "`--scheduler` needs Dask: pip install rgocp[dask] (or use the local pool)."
            ) from exc
        self._dd = dd
        self._cluster = None
        self._warm = False
        if kind == "local":
            import logging

            self.workers = int(value)
            self.name = f"dask local:{self.workers}"
            self._cluster = dd.LocalCluster(
                n_workers=self.workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                silence_logs=logging.ERROR,
            )
            self._client = dd.Client(self._cluster)
        else:
            self.name = f"dask {value}"
            try:
                self._client = dd.Client(value, timeout=connect_timeout)
            except (OSError, TimeoutError) as exc:
                raise InvalidInputError(
                    f"Cannot reach the Dask scheduler at {value} within {connect_timeout:g} s "
                    f"({type(exc).__name__}): is it running, and is the address right?"
                ) from exc
            self.workers = max(1, sum(self._client.nthreads().values()))

    def start(self, base: Mapping[str, Any], options: CaseOptions) -> None:
        """Warm every worker up once (the cluster itself started in the constructor)."""
        if not self._warm:
            self._client.run(warm_up, dict(base))
            self._warm = True

    def run(
        self, base: Mapping[str, Any], cases: Sequence[Case], options: CaseOptions
    ) -> Iterator[dict[str, Any]]:
        self.start(base, options)
        dd, client = self._dd, self._client
        # One future for the whole scenario (a scattered dict would become one future per key,
        # named by the key), under a fresh name so that runs never share it.
        (shared,) = client.scatter([dict(base)], broadcast=True, hash=False)
        queue = iter(cases)
        window = dd.as_completed()
        in_flight = 0

        def submit(count: int) -> int:
            added = 0
            for case in queue:
                window.add(client.submit(run_case, shared, case, options, pure=False))
                added += 1
                if added >= count:
                    break
            return added

        in_flight += submit(2 * self.workers)
        try:
            while in_flight:
                future = next(window)
                in_flight -= 1
                row = future.result()
                future.release()
                yield row
                in_flight += submit(1)
        finally:  # an interrupted run leaves nothing queued on the cluster
            left = list(window.futures)
            if left:
                client.cancel(left)
            shared.release()

    def close(self) -> None:
        self._client.close()
        if self._cluster is not None:
            self._cluster.close()


_ADDRESS = re.compile(r"^tcp://([^:/\s]+|\[[0-9a-fA-F:]+\]):(\d+)$")


def parse_scheduler(text: str) -> tuple[str, Any]:
    """``"local:W"`` -> ("local", W); ``"tcp://HOST:PORT"`` -> ("tcp", the address)."""
    if text.startswith("local:"):
        count = text.split(":", 1)[1]
        if not count.isdigit() or int(count) < 1:
            raise InvalidInputError(
                f"Expected `--scheduler local:W` with W a positive integer, got {text!r}."
            )
        return "local", int(count)
    match = _ADDRESS.match(text)
    if match is None or not 0 < int(match[2]) < 65536:
        raise InvalidInputError(
            f"Expected `--scheduler` to be local:W or tcp://HOST:PORT (port 1-65535), got {text!r}."
        )
    return "tcp", text


def make_executor(
    scheduler: str | None = None,
    workers: int | None = None,
    connect_timeout: float = CONNECT_TIMEOUT,
) -> Executor:
    """The executor of ``--scheduler`` / ``--workers``; connects (or fails) before any case."""
    from ..checks import as_positive_float

    connect_timeout = as_positive_float(connect_timeout, "--connect-timeout")
    if scheduler is not None:
        if workers is not None:
            raise InvalidInputError(
                "Expected either `--workers` (the local pool) or `--scheduler`, got both; "
                "with Dask give the worker count as `--scheduler local:W`."
            )
        kind, value = parse_scheduler(scheduler)
        return DaskExecutor(kind, value, connect_timeout)
    if workers == 1:
        return SerialExecutor()
    return PoolExecutor(workers)
