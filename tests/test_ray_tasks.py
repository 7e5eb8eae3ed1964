"""noodlesim.ray_tasks: the Ray backend of generate and bench (their own tests compare it with the local one)."""

import os

import noodlesim
from noodlesim.ray_tasks import BACKENDS, WORKER_ENV_VARS, check_backend, worker_env

import pytest


def test_a_worker_s_environment_carries_the_cpu_kernel_pins():
    env = worker_env()
    assert set(env) <= set(WORKER_ENV_VARS) and env["MUJOCO_GL"] == os.environ["MUJOCO_GL"]
    assert set(noodlesim.NUMPY_DISABLED_CPU_FEATURES.split()) <= set(env["NPY_DISABLE_CPU_FEATURES"].split())
    if noodlesim._X86:
        assert env["OPENBLAS_CORETYPE"] == noodlesim.OPENBLAS_CORE
    if noodlesim._X86 and noodlesim._cpu_has_avx2():
        assert {k: env[k] for k in noodlesim.TORCH_CPU_PINS} == noodlesim.TORCH_CPU_PINS


def test_a_backend_outside_the_choices_names_the_field_and_the_allowed_values():
    for backend in BACKENDS:
        check_backend(backend)
    with pytest.raises(ValueError, match="backend: must be one of local, ray, got 'slurm'"):
        check_backend("slurm")
    with pytest.raises(KeyError, match="got None"):
        check_backend(None, KeyError)


def test_every_call_runs_as_a_task_in_the_pinned_environment_and_a_task_s_error_is_raised(monkeypatch):
    pytest.importorskip("ray", reason="ray not installed (pip install ray==2.61.0)")
    from noodlesim import ray_tasks
    from noodlesim.ray_tasks import run_tasks

    # a variable this process does not have: a worker gets it only through the task's runtime
    # environment, as a cluster's worker gets the pins
    pinned = worker_env()
    monkeypatch.setattr(ray_tasks, "worker_env", lambda: {**pinned, "NOODLESIM_RAY_PROBE": "runtime_env"})
    assert "NOODLESIM_RAY_PROBE" not in os.environ

    # defined here, so that Ray ships them by value (a worker cannot import the test module)
    def environment(k):
        import noodlesim as ns  # in the worker, as a task's module does

        names = (*WORKER_ENV_VARS, "NOODLESIM_RAY_PROBE")
        return k, {name: os.environ.get(name) for name in names}, ns.numpy_kernel_problem()

    def fails(k):
        raise ValueError(f"task {k} fails")

    done: list[tuple] = []
    run_tasks(environment, [(k,) for k in range(3)], workers=2, on_done=done.append)
    assert sorted(k for k, _, _ in done) == [0, 1, 2]
    want = {name: pinned.get(name) for name in WORKER_ENV_VARS} | {"NOODLESIM_RAY_PROBE": "runtime_env"}
    for _, env, problem in done:
        assert env == want and problem is None
    with pytest.raises(ValueError, match="task 1 fails"):
        run_tasks(fails, [(1,)], workers=1)
