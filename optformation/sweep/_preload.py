"""Preload of the LocalCluster's worker processes: leave Ctrl-C to the client.

A terminal's Ctrl-C reaches every process of the foreground group, the
LocalCluster's worker processes included.  The client handles it (it cancels
the outstanding tasks, keeps the rows and closes the cluster), so the workers
ignore SIGINT instead of each printing a KeyboardInterrupt traceback.
"""

from __future__ import annotations

import signal
import threading


def dask_setup(worker) -> None:  # the hook dask calls for a preload module
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
