"""Dask clusters and clients for a run."""

from __future__ import annotations

import contextlib
import logging
import os
import platform
import signal
import threading
import warnings
from collections.abc import Iterator
from typing import TYPE_CHECKING

from geotrack.errors import GeotrackWarning, InputError

if TYPE_CHECKING:
    from distributed import Client, LocalCluster


def worker_count(n_workers: int | None) -> int:
    """Worker processes for a local cluster: ``n_workers``, at most the CPU count.

    The workers are single-threaded and CPU-bound, so more of them than CPUs
    only share the CPUs and the memory (each holds Open3D and a World); a
    larger request is capped with a :class:`~geotrack.errors.GeotrackWarning`.

    Parameters
    ----------
    n_workers : int, optional
        Requested workers (default: the CPU count).

    Returns
    -------
    int
        Workers to start (>= 1).
    """
    cpus = os.cpu_count() or 1
    if n_workers is None:
        return cpus
    if n_workers > cpus:
        warnings.warn(
            GeotrackWarning(
                f"n_workers {n_workers} capped at {cpus}, the CPU count of this machine",
                params=("n_workers",),
            ),
            stacklevel=2,
        )
        return cpus
    return n_workers


@contextlib.contextmanager
def _workers_ignore_sigint() -> Iterator[None]:
    """Start worker processes ignoring SIGINT (inherited across exec): a Ctrl-C at the
    terminal reaches the whole process group, and the client alone must answer it
    (it closes the cluster); the workers would each print a traceback."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def local_cluster(n_workers: int | None = None) -> LocalCluster:
    """A ``LocalCluster`` of single-threaded worker processes, set up for planning.

    Dask's default worker environment sets ``MALLOC_TRIM_THRESHOLD_``; setting
    it at all fixes glibc's mmap threshold at 128 kB, so every array above that
    (each cost evaluation's rays) is mapped, page-faulted and unmapped anew.
    These workers start without it, with glibc's adaptive default: measured on
    200 paper-like scenarios, 195 instead of 8,400 page faults and about 10 %
    less worker CPU time per scenario (results unchanged).

    The workers are quiet: their logs are silenced below CRITICAL, Python
    warnings ignored (``PYTHONWARNINGS``), and they ignore SIGINT, so that
    only the client answers a Ctrl-C (by closing the cluster).

    Parameters
    ----------
    n_workers : int, optional
        Worker processes (default: the CPU count; at most the CPU count,
        :func:`worker_count`).

    Returns
    -------
    distributed.LocalCluster
        Started; close it (or use it as a context manager) when done.
    """
    import dask
    from distributed import LocalCluster

    env = dict(dask.config.get("distributed.nanny.pre-spawn-environ", default={}))
    env.pop("MALLOC_TRIM_THRESHOLD_", None)
    env["PYTHONWARNINGS"] = "ignore"
    count = worker_count(n_workers)
    with (
        dask.config.set({"distributed.nanny.pre-spawn-environ": env}),
        _workers_ignore_sigint(),
        _caller_environment_kept(),
    ):
        return LocalCluster(
            n_workers=count,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.CRITICAL,
        )


@contextlib.contextmanager
def _caller_environment_kept() -> Iterator[None]:
    """Give ``os.environ`` back as it was: Dask's nanny writes the workers' pre-spawn
    variables (``PYTHONWARNINGS=ignore`` among them) into the *calling* process's
    environment, where every later subprocess would inherit them and be silenced."""
    before = dict(os.environ)
    try:
        yield
    finally:
        os.environ.clear()
        os.environ.update(before)


def open_client(
    stack: contextlib.ExitStack, scheduler: str | None, n_workers: int | None, timeout_s: float
) -> Client:
    """A Dask client: on ``scheduler`` when given, else on a new :func:`local_cluster`."""
    from distributed import Client

    if scheduler:
        check_address(scheduler)
        try:
            return stack.enter_context(Client(scheduler, timeout=timeout_s))
        except (OSError, ValueError) as exc:
            raise InputError(
                f"scheduler {scheduler}: cannot connect ({exc})", params=("scheduler",)
            ) from None
    cluster = stack.enter_context(local_cluster(n_workers))
    return stack.enter_context(Client(cluster))


def check_address(scheduler: str) -> None:
    """Refuse a scheduler address Dask cannot parse, before any client is made (a client
    that fails to start leaves shutdown noise behind).

    Parameters
    ----------
    scheduler : str
        ``tcp://host:port`` (or ``host:port``, ``tls://...``, ``inproc://...``).

    Raises
    ------
    InputError
        Not an address: no port, an unknown scheme, ...
    """
    from distributed.comm import get_address_host_port

    if scheduler.startswith("inproc://"):
        # an in-process scheduler is reachable only from the process that runs it
        parts = scheduler[len("inproc://") :].split("/")
        if len(parts) != 3 or parts[1] != str(os.getpid()):
            raise InputError(
                f"scheduler {scheduler!r}: an in-process (inproc://) address, reachable only "
                "from the process that runs it; give a tcp://host:port address",
                params=("scheduler",),
            )
        return
    try:
        get_address_host_port(scheduler)
    except (ValueError, TypeError) as exc:  # "missing port number", "unknown address scheme"
        raise InputError(
            f"scheduler {scheduler!r}: not an address such as tcp://host:8786 ({exc})",
            params=("scheduler",),
        ) from None


def machine_label(n: int | None) -> str:
    """Where the run went: ``n`` Dask workers (None: nothing computed) and this host."""
    cpu = platform.processor() or platform.machine()
    where = f"{n} Dask worker(s)" if n else "no new work (all scenarios resumed)"
    return f"{where}, client host {cpu} with {os.cpu_count()} CPU(s)"
