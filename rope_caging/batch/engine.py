"""The distributed engine behind ``rope-caging batch``: Dask.distributed, behind a small interface.

``Engine`` starts an embedded local cluster (one single-threaded worker process per ``workers``,
each under a nanny that restarts it if it dies) or connects to a running scheduler at
``address``. It submits tasks, says which have started (each task announces its start through a
worker event, so that a worker's start-up work never counts against a timeout), and recycles the
worker that runs a task past its timeout. Dask was chosen over Ray by measurement on the target
machine (bench/bench_batch.py --engines): a 2-worker local cluster starts in 1-3 s with about
250 MiB resident against 3-9 s and 0.7-1 GiB for Ray; per-task overhead is milliseconds for both
(Ray's lower), noise against planning times of seconds.
"""
from __future__ import annotations

import logging
import os
import threading
import time
from typing import Any, Callable

INSTALL_HINT = ("rope-caging batch needs Dask.distributed and pyarrow: pip install -e '.[batch]' "
                "(or: pip install 'dask[distributed]' pyarrow)")
TOPIC = "rope_caging.batch.start"


class EngineMissing(ImportError):
    """The optional engine is not installed."""


def _require() -> Any:
    try:
        import distributed  # noqa: F401
        import pyarrow  # noqa: F401
    except ImportError:
        raise EngineMissing(INSTALL_HINT) from None
    return distributed


class Engine:
    """A Dask client on an embedded local cluster (``address`` None) or on a real one."""

    def __init__(self, workers: int = 2, address: str | None = None,
                 quiet: bool = True) -> None:
        distributed = _require()
        import dask

        self.address = address
        self.workers = workers
        # one task per worker thread, so that a task the scheduler calls 'processing' is running;
        # a task whose worker dies is not retried on another (it would kill that one too)
        dask.config.set({"distributed.scheduler.allowed-failures": 0,
                         "distributed.scheduler.worker-saturation": 1.0})
        if quiet:
            for name in ("distributed", "distributed.nanny", "distributed.scheduler",
                         "distributed.worker", "distributed.core"):
                logging.getLogger(name).setLevel(logging.CRITICAL)
        self.cluster = None
        if address is None:
            # the stretch kernel runs numba threads: share the cores between the worker processes
            share = str(max(1, (os.cpu_count() or 1) // workers))
            env = {"NUMBA_NUM_THREADS": os.environ.get("NUMBA_NUM_THREADS", share),
                   "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", share)}
            self.cluster = distributed.LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True, env=env,
                preload=["rope_caging.batch.worker_setup"],
                dashboard_address=None, silence_logs=logging.CRITICAL if quiet else logging.WARNING)
            self.client = distributed.Client(self.cluster)
            self.client.wait_for_workers(workers)
        else:
            self.client = distributed.Client(address)
        self._started: dict[str, tuple[float, str]] = {}  # task name -> (time, worker)
        self._lock = threading.Lock()
        self.client.subscribe_topic(TOPIC, self._on_start)

    def _on_start(self, event: tuple[float, dict[str, Any]]) -> None:
        _stamp, msg = event
        with self._lock:
            self._started[msg["name"]] = (time.monotonic(), msg["worker"])

    def started(self, name: str) -> tuple[float, str] | None:
        """(monotonic time the driver heard of it, worker) once the task ``name`` has started."""
        with self._lock:
            return self._started.get(name)

    def forget(self, name: str) -> None:
        with self._lock:
            self._started.pop(name, None)

    def submit(self, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        return self.client.submit(fn, *args, pure=False, **kwargs)

    def processing(self) -> dict[str, list[str]]:
        """Worker address -> keys of the tasks it runs."""
        return {w: [str(k) for k in keys] for w, keys in self.client.processing().items()}

    def n_workers(self) -> int:
        return len(self.client.scheduler_info(n_workers=-1).get("workers", {}))

    def recycle(self, worker: str) -> str | None:
        """Kill and restart ``worker`` (stops a hung task). Returns an error text if that failed."""
        try:
            self.client.restart_workers([worker], timeout=120)
        except Exception as exc:  # noqa: BLE001 - a worker without nanny cannot be restarted
            try:
                self.client.retire_workers([worker], close_workers=True)
            except Exception:  # noqa: BLE001
                pass
            return f"{type(exc).__name__}: {exc}"
        return None

    def close(self) -> None:
        try:
            self.client.close(timeout=10)
        finally:
            if self.cluster is not None:
                self.cluster.close(timeout=10)


def announce(name: str) -> None:
    """Called by a task on its worker when it starts its real work."""
    try:
        from distributed import get_worker

        w = get_worker()
    except (ImportError, ValueError):
        return
    w.log_event(TOPIC, {"name": name, "worker": w.address})
    # the event leaves on the worker's batched stream (a few ms); let it go before the work
    # starts, so that a task which kills its process at once is still known to have started
    time.sleep(0.05)


def describe_death(exc: BaseException) -> str:
    """One line for a task whose worker died (os._exit, a segfault, the OOM killer)."""
    name = type(exc).__name__
    if name == "KilledWorker":
        return ("the worker process died while planning this input (a crash such as a segfault "
                "or os._exit, or its memory limit)")
    text = " ".join(str(exc).split())[:400]
    return f"{name}: {text}" if text else name
