"""Engines that run :func:`fit_chunk`: a local process pool, or a Dask cluster.

Both take the same task and report per-frame progress back to the driver: the process pool
through a multiprocessing queue, Dask through worker events (``log_event`` on the worker,
``subscribe_topic`` on the client). ``wait`` returns finished handles; ``result`` gives the
:class:`ChunkResult` or raises the task's exception.
"""

from __future__ import annotations

import concurrent.futures as cf
import ctypes
import ctypes.util
import multiprocessing
import os
import queue as queue_module
import sys
import time
import uuid
from concurrent.futures.process import BrokenProcessPool

from handviz.cluster.task import ChunkResult, fit_chunk

PROGRESS_TOPIC = "handviz-fit-progress"
WORKER_WAIT_S = 60
ENGINES = ("local", "dask", "ray")
# one BLAS thread a worker: the workers are the parallelism (Dask's nanny does the same)
_SINGLE_THREADED = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


#: a task reports its first frame at once, then at most this often (each report is a message)
PROGRESS_INTERVAL_S = 0.25
#: glibc's own ceilings for its dynamic thresholds (64-bit): what a long numpy run settles at
_MMAP_THRESHOLD_MAX = 32 << 20
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3


#: Dask settings of the cluster a run starts (scheduler and nannies in this process, workers
#: spawned): measured on this 2-core machine, an idle worker used 3.2 % of a core and this
#: process 3.6 %; with these, 0.4 % and 0.9 %
LOCAL_CLUSTER_CONFIG = {
    # not set in the workers (see undo_malloc_trim); the nanny would also leave it in this
    # process's environment, for the processes it starts later
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
    # the statistical profiler samples the task's stack every 10 ms (worth 2 to 8 % of a
    # busy worker's CPU here): a dashboard nicety, not needed for batch fitting
    "distributed.worker.profile.enabled": False,
    # the event loops' health check, 50 times a second in every server by default
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
    # the nannies' and workers' memory checks (10 a second by default): the tasks hold little
    "distributed.worker.memory.monitor-interval": "1s",
}


class EngineError(RuntimeError):
    """The engine cannot be used (not installed, cannot reach the scheduler)."""


def undo_malloc_trim() -> bool:
    """Give glibc's malloc back its large thresholds if ``MALLOC_TRIM_THRESHOLD_`` is set.

    Dask's nanny starts workers with ``MALLOC_TRIM_THRESHOLD_=65536``. Setting it also turns
    off glibc's dynamic mmap threshold, so every numpy temporary over 128 kB is a fresh mmap:
    the fitting then page-faults about 25 times as often and needs 1.7 times the CPU (measured
    on a 12-frame chunk). Returns True if it changed the thresholds.
    """
    if "MALLOC_TRIM_THRESHOLD_" not in os.environ or not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc (e.g. musl): nothing to undo
        return False
    ok = mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_MAX)
    return bool(ok and mallopt(_M_TRIM_THRESHOLD, 2 * _MMAP_THRESHOLD_MAX))


class _Throttled:
    """A task's progress callback: the first frame at once, then every PROGRESS_INTERVAL_S."""

    def __init__(self, key: str, send):
        self.key, self.send, self.last = key, send, None

    def __call__(self, done: int) -> None:
        now = time.monotonic()
        if self.last is None or now - self.last >= PROGRESS_INTERVAL_S:
            self.last = now
            self.send((self.key, done))


# -- local: a process pool ---------------------------------------------------------------------

_progress_queue = None


def _init_local(progress_queue) -> None:
    global _progress_queue
    _progress_queue = progress_queue
    undo_malloc_trim()  # inherited from a Dask nanny that ran in the driver before


def _local_task(key: str, path: str, start: int, stop: int, options: dict) -> ChunkResult:
    progress = _Throttled(key, _progress_queue.put) if _progress_queue is not None else None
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


class InlineEngine:
    """One worker: the tasks in a thread of this process, one at a time (no process to start,
    nothing to import again); the driver's loop goes on beside it."""

    name = "local"
    retryable: tuple = ()
    workers = 1

    def __init__(self):
        self._pool = cf.ThreadPoolExecutor(1, thread_name_prefix="handviz-fit")
        self._queue: queue_module.SimpleQueue = queue_module.SimpleQueue()

    def submit(self, key: str, path: str, start: int, stop: int, options: dict):
        progress = _Throttled(key, self._queue.put)
        return self._pool.submit(fit_chunk, path, start, stop, progress=progress, **options)

    def wait(self, handles, timeout: float):
        done, _ = cf.wait(handles, timeout=timeout, return_when=cf.FIRST_COMPLETED)
        return done

    def result(self, handle) -> ChunkResult:
        return handle.result()

    def cancel(self, handle) -> None:
        handle.cancel()

    def progress(self) -> list[tuple[str, int]]:
        out = []
        while not self._queue.empty():
            out.append(self._queue.get())
        return out

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


# -- dask: distributed -------------------------------------------------------------------------


def _dask_task(key: str, path: str, start: int, stop: int, options: dict) -> ChunkResult:
    from distributed import get_worker

    worker = get_worker()
    progress = _Throttled(key, lambda event: worker.log_event(PROGRESS_TOPIC, event))
    return fit_chunk(path, start, stop, progress=progress, **options)


def _malloc_plugin():
    from distributed.diagnostics.plugin import WorkerPlugin

    class UndoMallocTrim(WorkerPlugin):
        """On every worker, also those that join or restart later: see undo_malloc_trim."""

        name = "handviz-undo-malloc-trim"

        def setup(self, worker) -> None:
            undo_malloc_trim()

    return UndoMallocTrim()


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
        import dask

        self._cluster = None
        if address is None:
            with dask.config.set(LOCAL_CLUSTER_CONFIG):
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
        self.client.register_plugin(_malloc_plugin())  # workers of a cluster we joined
        self.workers = max(1, sum(self.client.nthreads().values()))
        self._progress: queue_module.SimpleQueue = queue_module.SimpleQueue()
        self._finished: queue_module.SimpleQueue = queue_module.SimpleQueue()
        self.client.subscribe_topic(PROGRESS_TOPIC, lambda event: self._progress.put(event[1]))

    def submit(self, key: str, path: str, start: int, stop: int, options: dict):
        task_key = f"handviz-fit-{key}-{uuid.uuid4().hex[:8]}"
        future = self.client.submit(_dask_task, key, path, start, stop, options, key=task_key)
        future.add_done_callback(self._finished.put)  # called from another thread
        return future

    def wait(self, handles, timeout: float):
        # a queue fed by the futures' callbacks, not distributed.wait: that is a round trip
        # through the client's event loop at each call (0.4 % of a core at 5 calls a second)
        handles = list(handles)
        done = {h for h in handles if h.done()}
        if done:
            return done
        try:
            self._finished.get(timeout=timeout)
        except queue_module.Empty:
            return set()
        return {h for h in handles if h.done()}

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
