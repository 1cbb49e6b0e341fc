"""Dask preload of a study's LocalCluster workers: a terminal's Ctrl-C reaches the whole process
group, workers included, and a worker that dies of it prints a traceback and loses its case
while the driver is already closing the cluster in order. So the workers ignore SIGINT; the
driver alone decides (it closes the cluster, which ends them), and a worker still dies with its
nanny if the driver is killed outright. Workers of an existing cluster (--scheduler) are not
touched."""

from __future__ import annotations

import signal
import threading


def dask_setup(worker) -> None:
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def sigint_ignored() -> bool:
    """Whether SIGINT is ignored in this process (a test asks the workers)."""
    return signal.getsignal(signal.SIGINT) == signal.SIG_IGN
