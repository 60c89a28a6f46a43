"""Executors: results of every task, in completion order, from a process pool and from Dask."""

from __future__ import annotations

import os

import pytest

from cosim.campaign.executors import DaskExecutor, ExecutorError, LocalExecutor, make_executor


def square_and_pid(x: int) -> tuple[int, int, int]:
    return x, x * x, os.getpid()


def fail_on_three(x: int) -> int:
    if x == 3:
        raise ValueError("three")
    return x


def test_local_pool_returns_every_result_from_worker_processes() -> None:
    with LocalExecutor(2) as ex:
        out = list(ex.map_unordered(square_and_pid, range(20)))
    assert sorted((x, y) for x, y, _ in out) == [(x, x * x) for x in range(20)]
    assert os.getpid() not in {p for _, _, p in out}


def test_local_pool_reraises_a_task_exception() -> None:
    with LocalExecutor(1) as ex, pytest.raises(ValueError, match="three"):
        list(ex.map_unordered(fail_on_three, range(6)))


def test_default_is_local_over_the_usable_cores() -> None:
    ex = make_executor()
    try:
        assert isinstance(ex, LocalExecutor) and ex.workers == len(os.sched_getaffinity(0))
    finally:
        ex.close()
    with pytest.raises(ExecutorError, match="--workers must be >= 1"):
        make_executor(workers=0)


def test_dask_local_cluster_runs_the_same_tasks() -> None:
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        ex = DaskExecutor(client)
        assert ex.workers == 2
        out = list(ex.map_unordered(square_and_pid, range(10)))
        ex.close()
    assert sorted((x, y) for x, y, _ in out) == [(x, x * x) for x in range(10)]


def test_unreachable_scheduler_is_one_clear_error() -> None:
    pytest.importorskip("distributed")
    with pytest.raises(ExecutorError, match="cannot connect to the Dask scheduler at 'tcp://127.0.0.1:9'"):
        DaskExecutor("tcp://127.0.0.1:9", timeout=1)
