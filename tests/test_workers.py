"""The worker pool kept across calls: the same processes and memos serve every call, the
warm-up runs first on each, a call closed early leaves no stale result behind."""

import os
import time

from acstudy.workers import WorkerDied, WorkerPool


def _pid(task, memo):
    memo.setdefault("calls", 0)
    memo["calls"] += 1
    return os.getpid(), memo["calls"], memo.get("warm")


def _warm(_, memo):
    memo["warm"] = os.getpid()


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
