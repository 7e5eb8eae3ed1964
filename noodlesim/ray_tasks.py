"""Tasks on a Ray cluster: ``--backend ray`` of ``noodlesim generate`` and ``noodlesim bench``.

Each task is one unit of resumable work (a dataset shard, a benchmark pile) that writes its own files
atomically under a directory every node sees, so a task lost with its node is simply made again by a
later ``--resume``. Ray is started here unless the process is already connected to a cluster.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any, Literal

import noodlesim
from noodlesim.config import literal_values

#: where the tasks of ``noodlesim generate`` and ``noodlesim bench`` run: ``local``, worker processes on
#: this machine; ``ray``, one Ray task per shard or pile (:func:`run_tasks`)
Backend = Literal["local", "ray"]
DEFAULT_BACKEND: Backend = "local"
BACKENDS: tuple[str, ...] = literal_values(Backend)

#: variables a worker process needs before it imports numpy, torch or mujoco: headless rendering, the
#: checkout's modules, and the CPU kernels every dataset was made with (:mod:`noodlesim`)
WORKER_ENV_VARS = (
    "MUJOCO_GL",
    "PYTHONPATH",
    "NPY_DISABLE_CPU_FEATURES",
    "OPENBLAS_CORETYPE",
    *noodlesim.TORCH_CPU_PINS,
)


class RayUnavailable(RuntimeError):
    """The ``ray`` package is not installed."""


def check_backend(backend: object, error: type[Exception] = ValueError) -> None:
    """Raises ``error`` naming the field and the allowed values unless ``backend`` is one of
    :data:`BACKENDS`."""
    if backend not in BACKENDS:
        raise error(f"backend: must be one of {', '.join(BACKENDS)}, got {backend!r}")


def worker_env() -> dict[str, str]:
    """The environment of every Ray worker: this process's values of :data:`WORKER_ENV_VARS` (set by
    ``import noodlesim``). A worker process of a cluster does not inherit this process's environment. A
    fresh worker has not loaded numpy when its task's module imports noodlesim, which pins the kernels
    itself; these hold them also in a worker that something else made load numpy first (the task would
    refuse to run there: its rows could differ from those made elsewhere)."""
    return {k: os.environ[k] for k in WORKER_ENV_VARS if os.environ.get(k)}


def run_tasks(
    fn: Callable[..., Any],
    calls: Sequence[tuple],
    workers: int,
    address: str | None = None,
    on_done: Callable[[Any], None] | None = None,
) -> None:
    """Runs ``fn(*args)`` for every ``args`` in ``calls`` as Ray tasks of one CPU each, at most
    ``workers`` of them at once on a local Ray instance (``address=None``), or on the cluster at
    ``address`` (as many as it schedules). ``on_done`` gets each task's return value as it finishes.
    A task's exception is raised here, after the tasks in flight are cancelled; tasks are not retried
    (a retry would only repeat a deterministic failure)."""
    try:
        import ray
    except ImportError as e:
        raise RayUnavailable("--backend ray needs the 'ray' package (pip install -e '.[ray]')") from e
    started = not ray.is_initialized()
    if started:
        kwargs: dict[str, Any] = dict(
            include_dashboard=False, log_to_driver=False, runtime_env={"env_vars": worker_env()}
        )
        if address:
            ray.init(address=address, **kwargs)
        else:
            ray.init(num_cpus=workers, object_store_memory=100 * 1024 * 1024, **kwargs)
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(fn)
        pending = {task.remote(*args): args for args in calls}
        try:
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
                for ref in done:
                    pending.pop(ref)
                    result = ray.get(ref)
                    if on_done is not None:
                        on_done(result)
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
    finally:
        if started:
            ray.shutdown()
