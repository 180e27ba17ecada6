"""Run tasks on Dask distributed: a LocalCluster by default (one worker process per core, one
thread each), or an existing scheduler (``tcp://HOST:8786``). Results stream back as completed;
a lost worker's tasks are rerun by the scheduler."""
from __future__ import annotations

import contextlib
import logging
import math
import os
import time

from snakevhc.app.sweep.grid import SweepError
from snakevhc.app.sweep.tasks import METRICS, Task, run_task, warm_up


def cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None, quiet: bool = True, env=None):
    """A ``distributed.Client``: attached to ``scheduler`` if given, else to a new LocalCluster on
    127.0.0.1 with ``workers`` (default: one per core) worker processes of one thread each
    (``env``: extra environment variables of the worker processes)."""
    from distributed import Client, LocalCluster
    level = logging.ERROR if quiet else logging.WARNING
    if scheduler:
        try:
            client = Client(scheduler, timeout="20s")
        except OSError as exc:  # nothing answers there: a user error, not a crash
            raise SweepError(f"--scheduler {scheduler}: cannot connect: {exc}") from None
        try:
            yield client
        finally:
            client.close()
        return
    cluster = LocalCluster(n_workers=workers or cores(), processes=True, threads_per_worker=1,
                           host="127.0.0.1", dashboard_address=None, silence_logs=level,
                           **({"env": dict(env)} if env else {}))
    client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


def warm_workers(client) -> dict:
    """Load the compiled kernels once in every worker (numba's on-disk cache is shared, so only
    the first process on a machine compiles); returns {worker address: seconds}."""
    return client.run(warm_up)


def submit(client, tasks: list[Task], fn=run_task, **kw):
    """Futures of ``fn(task)`` for every task (each keyed by its index, never cached as pure)."""
    return client.map(fn, tasks, pure=False, key=[f"snakevhc-task-{time.time_ns()}-{i}" for i in range(len(tasks))],
                      **kw)


def run_distributed(client, tasks: list[Task], on_result=None, fn=run_task, **kw) -> list[dict]:
    """Run every task; ``on_result(index, row)`` as each finishes; rows in task order."""
    from distributed import as_completed
    futs = submit(client, tasks, fn, **kw)
    index = {f.key: i for i, f in enumerate(futs)}
    rows: list = [None] * len(tasks)
    for fut in as_completed(futs):
        i = index[fut.key]
        try:
            rows[i] = fut.result()
        except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker: reported in the table, not fatal
            rows[i] = lost_row(tasks[i], exc)
        if on_result:
            on_result(i, rows[i])
    return rows


def lost_row(task: Task, exc: BaseException) -> dict:
    """The row of a task that raised instead of returning (a worker lost too often, a bug)."""
    return {"point": task.point, "perturb": task.perturb, "seed": task.seed, **dict.fromkeys(METRICS, math.nan),
            "status": "error", "t_stop": math.nan, "message": f"{type(exc).__name__}: {exc}", "wall_s": math.nan}


def run_serial(tasks: list[Task], on_result=None, fn=run_task, **kw) -> list[dict]:
    """The same tasks one after another in this process."""
    rows = []
    for i, t in enumerate(tasks):
        rows.append(fn(t, **kw))
        if on_result:
            on_result(i, rows[i])
    return rows


__all__ = ["cores", "dask_client", "run_distributed", "run_serial", "submit", "warm_workers"]
