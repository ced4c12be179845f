"""Dask preload for the local cluster's workers: Ctrl-C is the driver's to handle.

On a terminal, Ctrl-C reaches every process of the foreground group; the workers ignore it and
the driver cancels their tasks and closes the cluster (instead of each worker printing a
KeyboardInterrupt traceback)."""
import signal


def dask_setup(worker) -> None:  # noqa: ANN001 - the Dask preload hook
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread of the process: nothing to do
        pass
