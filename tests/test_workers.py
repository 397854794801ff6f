"""The worker pool kept across calls: the same processes and memos serve every call, the
warm-up runs first on each (with the study's workspace built when given one of its tasks), a
call closed early leaves no stale result behind, this process's own work goes on while the
workers compute."""

import os
import time
from collections import deque

from conftest import small_study, write_study

from acstudy.dispatch import warm_up
from acstudy.execute import RunTask
from acstudy.workers import WorkerDied, WorkerPool
from acstudy.workspace import Workspace


def _pid(task, memo):
    memo.setdefault("calls", 0)
    memo["calls"] += 1
    return os.getpid(), memo["calls"], memo.get("warm")


def _warm(task, memo):
    memo["warm"] = os.getpid() if task is None else task


def _warmed(task, memo):
    return memo.get("warm")


def _sleep(seconds, memo):
    time.sleep(seconds)
    return os.getpid()


def _die(task, memo):
    os._exit(3)


def test_the_same_workers_and_memos_serve_every_call():
    with WorkerPool(2, _warm) as pool:
        first = [value for _, ok, value in pool.run_unordered(_pid, range(6)) if ok]
        second = [value for _, ok, value in pool.run_unordered(_pid, range(6)) if ok]
    assert len(first) == len(second) == 6
    pids = {pid for pid, _, _ in first + second}
    assert len(pids) <= 2  # the pool's two processes, whichever was free
    assert all(warm == pid for pid, _, warm in first + second)  # warmed up, memo kept
    calls = {pid: max(c for p, c, _ in first + second if p == pid) for pid in pids}
    assert sum(calls.values()) == 12  # every call counted once, in its worker's memo


def test_the_warm_up_gets_the_pools_warm_task():
    with WorkerPool(2, _warm, "the study") as pool:
        warmed = [value for _, ok, value in pool.run_unordered(_warmed, range(4)) if ok]
    assert warmed == ["the study"] * 4


def test_a_study_task_warms_up_its_workspace_and_plant(tmp_path):
    """dispatch.warm_up with one of a study's tasks leaves that study's workspace, plant
    built, in the memo under the key every task of the study looks it up by."""
    data = small_study()
    path = write_study(tmp_path / "small.toml", data)
    run_id = Workspace(data, path, tmp_path / "out").study.runs[0].run_id
    task = RunTask(data, str(path), str(tmp_path / "out"), run_id)
    memo = {}
    warm_up(task, memo)
    ws = memo[task.workspace_key]
    assert isinstance(ws, Workspace) and "plant" in vars(ws)


def test_a_call_closed_early_replaces_its_busy_workers():
    with WorkerPool(2) as pool:
        calls = pool.run_unordered(_sleep, [0.0, 30.0, 30.0])
        task, ok, _ = next(calls)
        assert ok and task == 0.0
        begun = time.monotonic()
        calls.close()  # the two 30 s tasks are abandoned: their workers are terminated
        assert time.monotonic() - begun < 10.0
        after = [value for _, ok, value in pool.run_unordered(_sleep, [0.0, 0.0]) if ok]
    assert len(after) == 2  # no stale result of the abandoned tasks came back


def test_a_dead_worker_fails_its_task_and_is_replaced():
    with WorkerPool(1) as pool:
        (task, ok, error), = pool.run_unordered(_die, ["x"])
        assert not ok and isinstance(error, WorkerDied) and "code 3" in str(error)
        (_, ok, value), = pool.run_unordered(_pid, ["y"])
    assert ok and value[1] == 1  # a fresh worker, with a fresh memo


def test_idle_work_goes_on_while_the_workers_compute_and_may_queue_tasks():
    """idle() runs while both workers sleep (before any result), and the tasks it queues run;
    it is not called again once it returned False."""
    queue, calls, results = deque([1.0, 1.0]), [], []

    def idle():
        calls.append(len(results))
        queue.append(0.0)
        return len(calls) < 3

    with WorkerPool(2) as pool:
        for task, ok, _ in pool.run_unordered(_sleep, queue, idle=idle):
            assert ok
            results.append(task)
    assert calls == [0, 0, 0]  # all three before the first result
    assert sorted(results) == [0.0, 0.0, 0.0, 1.0, 1.0]
