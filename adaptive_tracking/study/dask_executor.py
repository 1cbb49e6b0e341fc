"""Running a study's cases on Dask (`dask.distributed`): a LocalCluster of `workers` processes
on this machine (one thread each, bound to 127.0.0.1), or an existing cluster's scheduler.

Each case is one future of `execution.run_case`, submitted with `retries`: a case whose worker
dies is rerun by the scheduler elsewhere (up to `distributed.scheduler.allowed-failures` times,
3 by default), one that raises is retried `retries` times. Results come back to this process
as they complete and `on_result(case, row)` stores each at once, so a killed worker loses only
the case it was running, and a killed driver only the cases still running. Workers start with
one BLAS thread: Dask's nanny sets OMP_NUM_THREADS, OPENBLAS_NUM_THREADS and MKL_NUM_THREADS to
1 before a worker starts (`distributed.nanny.pre-spawn-environ`), for LocalCluster and for
`dask worker` alike. On any exit (Ctrl-C included) the futures are cancelled and the client,
and the cluster this module started, are closed.

A cluster user starts the scheduler and the workers, then points the study at the scheduler:

    dask scheduler --host 127.0.0.1                      # prints tcp://127.0.0.1:8786
    dask worker tcp://127.0.0.1:8786 --nworkers 2 --nthreads 1
    adaptive-tracking study SPEC.toml --out DIR --scheduler tcp://127.0.0.1:8786

(the workers need adaptive_tracking importable: the same environment as the driver).

Submission order (`submission_order`): the controllers of one draw share its placement (the
same true arm and path), which the first of them to run computes and stores in the placement
cache. Submitted side by side, two workers would start them at once and both compute it; so
the draws go in blocks of SHARED_BLOCK (at least twice the worker threads), each block's first
controller for every draw, then its second, and so on: a draw's later controllers start a block
after its first and read the placement from the cache, and a study cut short still holds its
pairs but those of the last block.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import sys
import time

from adaptive_tracking.exceptions import StudyError

DEFAULT_DASHBOARD = "127.0.0.1:8787"
DEFAULT_RETRIES = 2
NO_WORKER_WARNING = 30.0  # s without a worker before saying so
SHARED_BLOCK = 8  # draws per block of `submission_order` (module docstring)


def submission_order(cases, threads: int = 0) -> list:
    """`cases` reordered for submission (module docstring): per block of max(SHARED_BLOCK,
    2 threads) consecutive draws (robot, draw), the first case of each draw, then the second,
    ...; within that, the study's own order."""
    block = max(SHARED_BLOCK, 2 * threads)
    groups: dict[tuple, list] = {}
    for case in cases:
        groups.setdefault((case.robot, case.frame, case.draw), []).append(case)
    draws = list(groups.values())
    ordered = []
    for start in range(0, len(draws), block):
        chunk = draws[start:start + block]
        for member in range(max(len(group) for group in chunk)):
            ordered.extend(group[member] for group in chunk if member < len(group))
    return ordered


def _import_distributed():
    try:
        import distributed
    except ImportError:
        raise StudyError("running a study on Dask needs dask.distributed: pip install "
                         "'adaptive_tracking[dask]' (or --workers 0 to run in this process)"
                         ) from None
    return distributed


def task_key(case) -> str:
    """A readable, unique Dask key (the dashboard shows its prefix)."""
    readable = re.sub(r"[^A-Za-z0-9_.]+", "_", f"{case.robot}-{case.controller}")[:40]
    return f"study_case-{readable}-d{case.draw}-{case.case_id[:16]}"


@contextlib.contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None,
                dashboard_address: str = DEFAULT_DASHBOARD):
    """A Client on a new LocalCluster (`workers` processes, one thread each, on 127.0.0.1) or
    on the scheduler at `scheduler`; closed (with the cluster) on the way out."""
    distributed = _import_distributed()
    from adaptive_tracking.io.outputs import deferred_signals

    cluster = client = None
    interrupted = False
    try:
        if scheduler is not None:
            try:
                client = distributed.Client(scheduler, timeout="15s")
            except (OSError, TimeoutError) as error:
                raise StudyError(f"--scheduler {scheduler}: cannot connect ({error}); start one "
                                 f"with `dask scheduler --host 127.0.0.1` and workers with "
                                 f"`dask worker {scheduler} --nworkers 2 --nthreads 1`") from None
        else:
            cluster = distributed.LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                dashboard_address=dashboard_address,
                preload=["adaptive_tracking.study.worker_setup"])
            client = distributed.Client(cluster)
        yield client
    except KeyboardInterrupt:
        interrupted = True
        raise
    finally:
        # A second Ctrl-C must not cut the shutdown short and leave workers running.
        with deferred_signals(reraise=False):
            if interrupted and cluster is not None:
                _stop_local_workers(cluster)
            if client is not None:
                with contextlib.suppress(Exception):
                    client.close(timeout=10)
            if cluster is not None:
                with contextlib.suppress(Exception):
                    cluster.close(timeout=20)


def quiet_cluster_logs() -> None:
    """After an interrupt: the comms a stopping cluster breaks log tracebacks at INFO and ERROR
    level (the scheduler's and nannies' loggers, in this process); the user gets the study's
    one line instead."""
    import logging

    # distributed's logging config gives some children levels of their own (tornado.application:
    # error), so the parents' level alone would not reach them: every logger under each prefix
    prefixes = ("distributed", "tornado", "asyncio")
    names = [name for name in list(logging.root.manager.loggerDict)
             if any(name == p or name.startswith(p + ".") for p in prefixes)]
    for name in {*prefixes, *names}:
        logging.getLogger(name).setLevel(logging.CRITICAL)


def _stop_local_workers(cluster) -> None:
    """After an interrupt: end this LocalCluster's worker processes at once (SIGKILL, their
    nannies told not to restart them). A worker busy with a case cannot stop it, and its nanny
    would wait 4 s before killing it anyway; the case is lost either way (only finished cases
    are kept)."""
    quiet_cluster_logs()
    for nanny in list(getattr(cluster, "workers", {}).values()):
        with contextlib.suppress(Exception):
            nanny.auto_restart = False
            process = getattr(getattr(nanny, "process", None), "process", None)
            pid = getattr(process, "pid", None)
            if pid:
                os.kill(pid, signal.SIGKILL)


def dashboard_link(client) -> str | None:
    """The dashboard's address, or None when the scheduler serves none (no bokeh)."""
    try:
        services = client.scheduler_info().get("services", {})
    except Exception:  # noqa: BLE001 - only for a message
        services = {}
    if "dashboard" not in services:
        return None
    return client.dashboard_link


def run_on_client(client, cases, on_result, on_failure, on_progress, retries: int = DEFAULT_RETRIES,
                  poll: float = 0.5) -> None:
    """Submit every case as a future and hand each result to `on_result(case, row)` as it
    completes; a case that failed beyond its retries (or whose workers kept dying) goes to
    `on_failure(case, exception)`. `on_progress(running=...)` is called about every `poll` s.
    On any exit the futures not yet done are cancelled."""
    distributed = _import_distributed()
    from adaptive_tracking.study.execution import run_case

    case_of = {}
    for case in submission_order(cases, sum(client.nthreads().values())):
        future = client.submit(run_case, case, key=task_key(case), retries=retries, pure=False)
        case_of[future] = case
    pending = set(case_of)
    idle_since, warned = time.monotonic(), False
    try:
        while pending:
            try:
                done, pending = distributed.wait(pending, timeout=poll,
                                                 return_when="FIRST_COMPLETED")
            except TimeoutError:
                done = set()
            for future in done:
                case = case_of.pop(future)
                if future.status == "finished":
                    on_result(case, future.result())
                else:
                    error = future.exception() if future.status == "error" else None
                    on_failure(case, error or RuntimeError(f"future {future.status}"))
                future.release()
            threads = sum(client.nthreads().values())
            on_progress(running=min(threads, len(pending)))
            if threads:
                idle_since = time.monotonic()
            elif not warned and time.monotonic() - idle_since > NO_WORKER_WARNING:
                warned = True  # the cases wait until a worker connects
                print(f"\nwarning: the scheduler has no workers (for {NO_WORKER_WARNING:g} s); "
                      f"start some with `dask worker {client.scheduler.address} --nthreads 1`",
                      file=sys.stderr, flush=True)
    except KeyboardInterrupt:
        quiet_cluster_logs()
        raise
    finally:
        if pending:
            with contextlib.suppress(Exception):
                client.cancel(list(pending), force=True)
