"""Dask clusters and clients for a run."""

from __future__ import annotations

import contextlib
import logging
import os
import platform
from typing import TYPE_CHECKING

from geotrack.errors import InputError

if TYPE_CHECKING:
    from distributed import Client, LocalCluster


def local_cluster(n_workers: int | None = None) -> LocalCluster:
    """A ``LocalCluster`` of single-threaded worker processes, set up for planning.

    Dask's default worker environment sets ``MALLOC_TRIM_THRESHOLD_``; setting
    it at all fixes glibc's mmap threshold at 128 kB, so every array above that
    (each cost evaluation's rays) is mapped, page-faulted and unmapped anew.
    These workers start without it, with glibc's adaptive default: measured on
    200 paper-like scenarios, 195 instead of 8,400 page faults and about 10 %
    less worker CPU time per scenario (results unchanged).

    Parameters
    ----------
    n_workers : int, optional
        Worker processes (default: the CPU count).

    Returns
    -------
    distributed.LocalCluster
        Started; close it (or use it as a context manager) when done.
    """
    import dask
    from distributed import LocalCluster

    env = dict(dask.config.get("distributed.nanny.pre-spawn-environ", default={}))
    env.pop("MALLOC_TRIM_THRESHOLD_", None)
    with dask.config.set({"distributed.nanny.pre-spawn-environ": env}):
        return LocalCluster(
            n_workers=n_workers or os.cpu_count() or 1,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        )


def open_client(
    stack: contextlib.ExitStack, scheduler: str | None, n_workers: int | None, timeout_s: float
) -> Client:
    """A Dask client: on ``scheduler`` when given, else on a new :func:`local_cluster`."""
    from distributed import Client

    if scheduler:
        try:
            return stack.enter_context(Client(scheduler, timeout=timeout_s))
        except OSError as exc:
            raise InputError(
                f"scheduler {scheduler}: cannot connect ({exc})", params=("scheduler",)
            ) from None
    cluster = stack.enter_context(local_cluster(n_workers))
    return stack.enter_context(Client(cluster))


def machine_label(n: int | None) -> str:
    """Where the run went: ``n`` Dask workers (None: nothing computed) and this host."""
    cpu = platform.processor() or platform.machine()
    where = f"{n} Dask worker(s)" if n else "no new work (all scenarios resumed)"
    return f"{where}, client host {cpu} with {os.cpu_count()} CPU(s)"
