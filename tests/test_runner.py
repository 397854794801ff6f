"""Whole studies: results layout, failures isolated, resume after interruption, executors."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from conftest import small_study, write_study
from test_plugins import make_distribution

from acstudy.cache import design_cache
from acstudy.runner import run_study

FLAKY = """
    import numpy as np
    from pydantic import BaseModel
    from acstudy import hookimpl
    from acstudy_control.hold import Hold

    class Params(BaseModel):
        fail_at: float

    class Flaky(Hold):
        def __init__(self, params, context):
            super().__init__(params, context)
            self.fail_at = params.fail_at

        def step(self, t, measurements, references):
            if t >= self.fail_at:
                raise RuntimeError("actuator map lookup failed")
            return super().step(t, measurements, references)

    @hookimpl
    def acstudy_register_controllers(register):
        register("flaky", Flaky, params=Params)
"""


def run_cli(*args, env=None, **kwargs):
    return subprocess.run([sys.executable, "-m", "acstudy.cli", *map(str, args)],
                          capture_output=True, text=True, env=env, **kwargs)


def test_full_results_layout(study_file, tmp_path):
    out = tmp_path / "results"
    assert run_study(study_file, out) == 0
    d = out / "small"
    for name in ("study.toml", "manifest.json", "metrics.parquet", "metrics.csv",
                 "recording.rrd", "report.md"):
        assert (d / name).is_file(), name
    manifest = json.loads((d / "manifest.json").read_text())
    assert [r["status"] for r in manifest["runs"]] == ["ok"] * 4
    assert manifest["baseline"] == "pi"
    for key in ("python", "acstudy", "numpy", "pydantic", "rerun-sdk"):
        assert key in manifest["versions"]
    trace = pq.read_table(d / "traces" / "pi--step--seed0.parquet")
    assert {"time", "output/y", "reference/y", "input/u", "measurement/y"} <= \
        set(trace.column_names)
    meta = json.loads(trace.schema.metadata[b"acstudy"])
    assert meta["units"]["output/y"] == "K" and meta["controller"] == "pi"
    metrics = pd.read_parquet(d / "metrics.parquet")
    assert set(metrics.columns) >= {"run_id", "controller", "scenario", "seed", "metric", "unit",
                                    "value", "relative"}
    j = metrics[metrics.metric == "J"].set_index("run_id")["value"]
    assert j["pi--step--seed0"] == pytest.approx(1.0)
    assert not list(d.rglob("*.tmp"))


def test_failing_plugin_run_does_not_stop_the_others(tmp_path):
    make_distribution(tmp_path / "site", "flaky-plugin", {"flaky_plugin": FLAKY},
                      {"flaky": "flaky_plugin"})
    data = small_study()
    data["controllers"]["flaky"] = {"plugin": "flaky", "params": {"fail_at": 0.5}}
    data["run"] = {"seeds": [0]}
    path = write_study(tmp_path / "study.toml", data)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path / "site"),
                                                      os.environ.get("PYTHONPATH", "")]))
    result = run_cli("run", path, "-o", tmp_path / "out", "-j", "2", env=env)
    assert result.returncode == 1, result.stderr
    manifest = json.loads((tmp_path / "out" / "small" / "manifest.json").read_text())
    status = {r["run_id"]: r for r in manifest["runs"]}
    assert status["pi--step--seed0"]["status"] == "ok"
    assert status["slow--step--seed0"]["status"] == "ok"
    failed = status["flaky--step--seed0"]
    assert failed["status"] == "failed" and failed["failed_at"] == pytest.approx(0.5)
    assert "actuator map lookup failed" in failed["reason"]
    trace = pd.read_parquet(tmp_path / "out" / "small" / failed["trace"])
    assert trace["time"].iloc[-1] == pytest.approx(0.4)
    assert "Traceback" not in result.stderr


def test_interrupted_study_resumes(tmp_path):
    data = small_study()
    data["scenarios"]["step"].update(duration=100.0, sample_time=0.005)
    data["run"] = {"seeds": [0, 1, 2]}
    path = write_study(tmp_path / "study.toml", data)
    out = tmp_path / "out"
    # SIG_DFL in the child: a shell running the tests in the background ignores SIGINT, the
    # child would inherit that and Python would not install its KeyboardInterrupt handler
    process = subprocess.Popen([sys.executable, "-m", "acstudy.cli", "run", str(path), "-o",
                                str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True,
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    runs = out / "small" / "runs"
    deadline = time.time() + 120
    while time.time() < deadline and not (runs.is_dir() and any(runs.glob("*.json"))):
        time.sleep(0.05)
    for _ in range(3):  # once is enough; again in case a C extension swallowed it (not sooner:
        process.send_signal(signal.SIGINT)  # a second one would hit the interpreter's exit)
        try:
            _, err = process.communicate(timeout=20)
            break
        except subprocess.TimeoutExpired:
            continue
    else:
        _, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    completed = sorted(p.stem for p in runs.glob("*.json"))
    assert 1 <= len(completed) < 6
    for path_ in (out / "small").rglob("*"):
        assert not path_.name.endswith(".tmp"), path_
        if path_.suffix == ".parquet":
            pq.read_table(path_)
        if path_.suffix == ".json":
            json.loads(path_.read_text())
    result = run_cli("run", path, "-o", out)
    assert result.returncode == 0, result.stderr
    assert f"{6 - len(completed)} runs to do" in result.stderr
    manifest = json.loads((out / "small" / "manifest.json").read_text())
    assert [r["status"] for r in manifest["runs"]] == ["ok"] * 6


def _metrics(directory):
    table = pd.read_parquet(directory / "metrics.parquet")
    table = table[table.metric != "time_ratio"]  # wall-clock based
    return table.sort_values(["run_id", "metric", "signal"]).reset_index(drop=True)


@pytest.mark.filterwarnings("ignore")
def test_same_metrics_for_j1_j2_and_dask(study_file, tmp_path):
    from distributed import LocalCluster
    assert run_study(study_file, tmp_path / "j1", jobs=1) == 0
    assert run_study(study_file, tmp_path / "j2", jobs=2) == 0
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        assert run_study(study_file, tmp_path / "dask", scheduler=cluster.scheduler_address) == 0
    messages = []
    assert run_study(study_file, tmp_path / "local", scheduler="local:2",
                     progress=lambda m, done=None, total=None: messages.append(m)) == 0
    assert any("local Dask cluster of 2 workers, dashboard http" in m for m in messages)
    reference = _metrics(tmp_path / "j1" / "small")
    assert len(reference) > 20
    for other in ("j2", "dask", "local"):
        pd.testing.assert_frame_equal(reference, _metrics(tmp_path / other / "small"),
                                      check_exact=True)


def test_a_dask_worker_without_the_results_directory_is_told_why(study_file, tmp_path):
    """A run on a Dask worker that does not see the results directory (no shared file
    system) refuses with the reason instead of failing somewhere inside the run."""
    from distributed import Client, LocalCluster

    from acstudy.dispatch import WorkerSetupError, _on_dask_worker
    from acstudy.execute import RunTask, execute_run
    task = RunTask({}, str(study_file), str(tmp_path / "elsewhere" / "small"), "pi--step--seed0")
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        with pytest.raises(WorkerSetupError, match="same absolute paths"):
            client.submit(_on_dask_worker, execute_run, task, pure=False).result()


def test_rerun_skips_completed_runs_unless_forced(study_file, tmp_path):
    messages = []
    say = lambda message, done=None, total=None: messages.append(message)  # noqa: E731
    run_study(study_file, tmp_path, progress=say)
    assert any("4 runs to do" in m for m in messages)
    messages.clear()
    run_study(study_file, tmp_path, progress=say)
    assert any("0 runs to do" in m for m in messages)
    messages.clear()
    run_study(study_file, tmp_path, progress=say, force=True)
    assert any("4 runs to do" in m for m in messages)


def test_changed_declaration_reruns(study_file, tmp_path):
    run_study(study_file, tmp_path)
    data = small_study()
    data["controllers"]["slow"]["params"]["loops"][0]["kp"] = 0.7
    write_study(study_file, data)
    messages = []
    run_study(study_file, tmp_path, progress=lambda m, done=None, total=None: messages.append(m))
    assert any("2 runs to do" in m for m in messages)


def test_design_cache_builds_once(tmp_path):
    calls = []

    def build():
        calls.append(1)
        return {"K": np.eye(2), "gamma": np.array(0.3)}
    first = design_cache(tmp_path / "c.npz", build)
    second = design_cache(tmp_path / "c.npz", build)
    assert len(calls) == 1
    assert np.array_equal(first["K"], second["K"]) and float(second["gamma"]) == 0.3


def test_same_study_and_seed_give_equal_recordings(study_file, tmp_path):
    from acstudy.viewer import rerun_command
    for name in ("a", "b"):
        assert run_study(study_file, tmp_path / name) == 0
    first, second = (tmp_path / n / "small" / "recording.rrd" for n in ("a", "b"))
    verify = subprocess.run([*rerun_command(), "rrd", "verify", str(first)],
                            capture_output=True, text=True)
    assert verify.returncode == 0, verify.stderr
    compare = subprocess.run([*rerun_command(), "rrd", "compare", str(first), str(second)],
                             capture_output=True, text=True)
    assert compare.returncode == 0, compare.stdout + compare.stderr


def test_a_malformed_local_cluster_is_refused_before_anything_runs(study_file, tmp_path):
    done = run_cli("run", study_file, "-o", tmp_path / "out", "--scheduler", "local:0")
    assert done.returncode == 2
    assert "--scheduler: 'local:0': expected local:N" in done.stderr
    assert not (tmp_path / "out").exists()


def test_progress_counts_runs_and_extrapolates_the_time_left():
    from acstudy.runner import progress_line
    line = progress_line(3, 1, 10, 2, started=time.monotonic() - 30.0)  # 10 s per run
    assert line == "3/10, 1 failed, 2 running, about 70 s left"
    assert progress_line(9, 0, 10, 2, time.monotonic() - 900.0) == \
        "9/10, 0 failed, 1 running, about 2 min left"
    assert progress_line(2, 0, 40, None, time.monotonic() - 60.0).endswith("about 19 min left")
    assert progress_line(5, 0, 5, 4, time.monotonic()) == "5/5, 0 failed, 0 running"
