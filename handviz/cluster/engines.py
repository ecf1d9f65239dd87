"""Engines that run :func:`fit_chunk`: a local process pool, or a Dask cluster.

Both take the same task and report per-frame progress back to the driver: the process pool
through a multiprocessing queue, Dask through worker events (``log_event`` on the worker,
``subscribe_topic`` on the client). ``wait`` returns finished handles; ``result`` gives the
:class:`ChunkResult` or raises the task's exception.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
import queue as queue_module
import uuid
from concurrent.futures.process import BrokenProcessPool

from handviz.cluster.task import ChunkResult, fit_chunk

PROGRESS_TOPIC = "handviz-fit-progress"
WORKER_WAIT_S = 60
ENGINES = ("local", "dask", "ray")
# one BLAS thread a worker: the workers are the parallelism (Dask's nanny does the same)
_SINGLE_THREADED = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


class EngineError(RuntimeError):
    """The engine cannot be used (not installed, cannot reach the scheduler)."""


# -- local: a process pool ---------------------------------------------------------------------

_progress_queue = None


def _init_local(progress_queue) -> None:
    global _progress_queue
    _progress_queue = progress_queue


def _local_task(key: str, path: str, start: int, stop: int, options: dict) -> ChunkResult:
    def progress(done: int) -> None:
        if _progress_queue is not None:
            _progress_queue.put((key, done))

    return fit_chunk(path, start, stop, progress=progress, **options)


class LocalEngine:
    """A pool of ``workers`` processes on this machine (spawned, one BLAS thread each)."""

    name = "local"
    #: errors after which the task is run again on a fresh pool (a worker process died)
    retryable = (BrokenProcessPool,)

    def __init__(self, workers: int | None = None):
        self.workers = workers or os.cpu_count() or 1
        self._ctx = multiprocessing.get_context("spawn")
        self._queue = self._ctx.Queue()
        for name, value in _SINGLE_THREADED.items():
            os.environ.setdefault(name, value)
        self._pool = self._new_pool()

    def _new_pool(self) -> cf.ProcessPoolExecutor:
        return cf.ProcessPoolExecutor(
            self.workers, mp_context=self._ctx, initializer=_init_local, initargs=(self._queue,)
        )

    def submit(self, key: str, path: str, start: int, stop: int, options: dict):
        try:
            return self._pool.submit(_local_task, key, path, start, stop, options)
        except BrokenProcessPool:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = self._new_pool()
            return self._pool.submit(_local_task, key, path, start, stop, options)

    def wait(self, handles, timeout: float):
        done, _ = cf.wait(handles, timeout=timeout, return_when=cf.FIRST_COMPLETED)
        return done

    def result(self, handle) -> ChunkResult:
        return handle.result()

    def cancel(self, handle) -> None:
        handle.cancel()

    def progress(self) -> list[tuple[str, int]]:
        out = []
        while True:
            try:
                out.append(self._queue.get_nowait())
            except queue_module.Empty:
                return out

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)
        self._queue.close()


# -- dask: distributed -------------------------------------------------------------------------


def _dask_task(key: str, path: str, start: int, stop: int, options: dict) -> ChunkResult:
    from distributed import get_worker

    worker = get_worker()

    def progress(done: int) -> None:
        worker.log_event(PROGRESS_TOPIC, (key, done))

    return fit_chunk(path, start, stop, progress=progress, **options)


class DaskEngine:
    """Tasks on a Dask cluster: the one at ``address``, else a LocalCluster started for the run.

    The scheduler runs a dead worker's tasks again on another (up to
    ``distributed.scheduler.allowed-failures`` times); results come back once per task.
    """

    name = "dask"
    retryable: tuple = ()

    def __init__(self, workers: int | None = None, address: str | None = None):
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise EngineError(
                "the dask engine needs Dask's distributed: pip install 'handviz[cluster]'"
            ) from None
        self._cluster = None
        if address is None:
            self._cluster = LocalCluster(
                n_workers=workers or os.cpu_count() or 1,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address="127.0.0.1:0",
            )
            address = self._cluster.scheduler_address
        elif workers is not None:
            raise EngineError(
                "--workers starts a local cluster; with --address the cluster has its own"
            )
        try:
            self.client = Client(address, timeout="20s")
        except OSError as exc:
            self.close()
            raise EngineError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
        from distributed.exceptions import WorkerStartTimeoutError

        try:
            self.client.wait_for_workers(1, timeout=WORKER_WAIT_S)
        except (TimeoutError, WorkerStartTimeoutError):
            self.close()
            raise EngineError(
                f"no Dask worker joined the scheduler at {address} within {WORKER_WAIT_S} s"
            ) from None
        self.workers = max(1, sum(self.client.nthreads().values()))
        self._progress: queue_module.SimpleQueue = queue_module.SimpleQueue()
        self.client.subscribe_topic(PROGRESS_TOPIC, lambda event: self._progress.put(event[1]))

    def submit(self, key: str, path: str, start: int, stop: int, options: dict):
        task_key = f"handviz-fit-{key}-{uuid.uuid4().hex[:8]}"
        return self.client.submit(_dask_task, key, path, start, stop, options, key=task_key)

    def wait(self, handles, timeout: float):
        from distributed import wait
        from distributed.client import TimeoutError as DaskTimeout

        try:
            done, _ = wait(list(handles), timeout=timeout, return_when="FIRST_COMPLETED")
        except (DaskTimeout, TimeoutError):
            return set()
        return done

    def result(self, handle) -> ChunkResult:
        return handle.result()

    def cancel(self, handle) -> None:
        handle.cancel()

    def progress(self) -> list[tuple[str, int]]:
        out = []
        while not self._progress.empty():
            key, done = self._progress.get()
            out.append((key, done))
        return out

    def close(self) -> None:
        client = getattr(self, "client", None)
        if client is not None:
            try:
                client.unsubscribe_topic(PROGRESS_TOPIC)
            except ValueError:
                pass  # closed before it subscribed
            client.close()
        if self._cluster is not None:
            self._cluster.close()


def make_engine(name: str, workers: int | None = None, address: str | None = None):
    """The engine called ``name`` (one of ENGINES)."""
    if workers is not None and workers < 1:
        raise ValueError(f"--workers must be at least 1, got {workers}")
    if name == "local":
        if address is not None:
            raise EngineError("--address needs a cluster engine (--engine dask)")
        return LocalEngine(workers)
    if name == "dask":
        return DaskEngine(workers, address)
    if name == "ray":
        raise EngineError(
            "the ray engine is not installed in handviz; use --engine dask "
            "(pip install 'handviz[cluster]'), which runs the same task on a Dask cluster"
        )
    raise ValueError(f"unknown engine {name!r}; choose one of {', '.join(ENGINES)}")
