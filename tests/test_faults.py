"""Faults a study survives: damaged caches and results, a full disk, a killed worker or main
process, two runs of one study, interrupted writes, and `acstudy report` on damaged results.
Each ends in a correct recovery, or one clear line with the documented exit code."""

import errno
import hashlib
import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq
import pytest
from conftest import small_study, write_study
from test_plugins import make_distribution

from acstudy import cli
from acstudy.atomic import atomic_directory, atomic_path, is_temp_name, remove_stale_temps
from acstudy.results import lock_results
from acstudy.runner import run_study

CACHING = """
    import os
    from pathlib import Path

    import numpy as np
    from pydantic import BaseModel

    from acstudy import ModelRef, hookimpl
    from acstudy_control.hold import Hold

    def note(what):
        with open(os.environ["ACSTUDY_TEST_LOG"], "a") as log:
            log.write(what + "\\n")

    class Table:
        def __init__(self, values):
            self.values = values

        def save(self, directory):
            with open(Path(directory) / "table.npz", "wb") as handle:
                np.savez(handle, values=self.values)

    class Builder:
        def __init__(self, params):
            pass

        def build(self, context):
            note("model")
            return Table(np.linspace(0.0, 1.0, 5000))

        def load(self, directory):
            with np.load(Path(directory) / "table.npz") as data:
                return Table(data["values"])

    class Params(BaseModel):
        model: ModelRef

    class Designed(Hold):
        def __init__(self, params, context):
            super().__init__(None, context)
            def design():
                note("design")
                return {"K": np.linspace(0.0, 1.0, 5000)}
            self.gain = context.design_cache(design)["K"]
            assert self.gain.shape == (5000,)
            assert context.models[params.model].values.shape == (5000,)

    class Broken(Builder):
        def build(self, context):
            raise ValueError("no table here")

    @hookimpl
    def acstudy_register_model_builders(register):
        register("table", Builder)
        register("broken-table", Broken)

    @hookimpl
    def acstudy_register_controllers(register):
        register("designed", Designed, params=Params)
"""


def run_cli(*args, env=None, **kwargs):
    return subprocess.run([sys.executable, "-m", "acstudy.cli", *map(str, args)],
                          capture_output=True, text=True, env=env, **kwargs)


def one_line_error(result, code):
    """The command failed with ``code`` and a last stderr line that is the error, and no
    traceback; returns that line."""
    assert result.returncode == code, result.stdout + result.stderr
    assert "Traceback" not in result.stderr, result.stderr
    lines = result.stderr.strip().splitlines()
    assert lines, "no message"
    return lines[-1]


def tree_digest(directory: Path) -> dict[str, str]:
    return {str(p.relative_to(directory)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(directory.rglob("*")) if p.is_file() and p.name != ".lock"}


def truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def long_study(tmp_path, seeds=(0, 1, 2, 3), duration=100.0):
    """The small study with runs long enough (20000 steps) to be interrupted."""
    data = small_study()
    data["scenarios"]["step"].update(duration=duration, sample_time=0.005)
    data["run"] = {"seeds": list(seeds)}
    return write_study(tmp_path / "study.toml", data)


def children(pid: int) -> list[int]:
    """Processes whose parent is ``pid`` (Linux /proc)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                found.append(int(entry.name))
    return found


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def wait_for(condition, timeout: float, step: float = 0.05) -> float:
    """Seconds until ``condition()`` held; fails after ``timeout``."""
    start = time.monotonic()
    while not condition():
        assert time.monotonic() - start < timeout, "timed out"
        time.sleep(step)
    return time.monotonic() - start


@pytest.fixture(scope="module")
def result_dir(tmp_path_factory):
    """A complete small study result (4 runs), built once; tests copy it."""
    root = tmp_path_factory.mktemp("results")
    study = write_study(root / "small.toml", small_study())
    assert run_study(study, root / "out") == 0
    return root / "out" / "small"


@pytest.fixture
def results_copy(result_dir, tmp_path):
    copy = tmp_path / "copy" / "small"
    shutil.copytree(result_dir, copy)
    return copy


# -- damaged caches and results --------------------------------------------------------------

def test_truncated_model_and_design_caches_are_rebuilt(tmp_path):
    make_distribution(tmp_path / "site", "caching-plugin", {"caching_plugin": CACHING},
                      {"caching": "caching_plugin"})
    data = small_study()
    data["models"] = {"table": {"plugin": "table"}}
    data["controllers"]["designed"] = {"plugin": "designed", "params": {"model": "table"}}
    data["run"] = {"seeds": [0]}
    path = write_study(tmp_path / "study.toml", data)
    log = tmp_path / "log"
    env = dict(os.environ, ACSTUDY_TEST_LOG=str(log),
               ACSTUDY_DESIGN_CACHE="off",  # the results directory's caches alone
               PYTHONPATH=os.pathsep.join([str(tmp_path / "site"),
                                           os.environ.get("PYTHONPATH", "")]))
    out = tmp_path / "out"
    assert run_cli("run", path, "-o", out, env=env).returncode == 0
    assert log.read_text().split() == ["model", "design"]
    cache = out / "small" / "cache"
    (model_file,) = cache.glob("models/table-*/table.npz")
    (design_file,) = cache.glob("controllers/designed-*.npz")

    truncate(model_file)  # a cache file damaged after it was written
    result = run_cli("run", path, "-o", out, "--force", env=env)
    assert result.returncode == 0, result.stderr
    assert log.read_text().split() == ["model", "design", "model"]  # design still good
    truncate(design_file)
    result = run_cli("run", path, "-o", out, "--force", env=env)
    assert result.returncode == 0, result.stderr
    assert log.read_text().split() == ["model", "design", "model", "design"]
    result = run_cli("run", path, "-o", out, "--force", env=env)
    assert log.read_text().split() == ["model", "design", "model", "design"]  # both good again
    manifest = json.loads((out / "small" / "manifest.json").read_text())
    assert [r["status"] for r in manifest["runs"]] == ["ok"] * 3


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_model_that_cannot_be_built_fails_only_the_runs_that_use_it(tmp_path, jobs):
    """Built while the workers design (-j 2) or before (-j 1): the designs on the other model
    and on none go on."""
    make_distribution(tmp_path / "site", "caching-plugin", {"caching_plugin": CACHING},
                      {"caching": "caching_plugin"})
    data = small_study()
    data["models"] = {"broken": {"plugin": "broken-table"}, "table": {"plugin": "table"}}
    data["controllers"]["designed"] = {"plugin": "designed", "params": {"model": "broken"}}
    data["controllers"]["fine"] = {"plugin": "designed", "params": {"model": "table"}}
    data["run"] = {"seeds": [0]}
    path = write_study(tmp_path / "study.toml", data)
    log = tmp_path / "log"
    env = dict(os.environ, ACSTUDY_TEST_LOG=str(log), ACSTUDY_DESIGN_CACHE="off",
               PYTHONPATH=os.pathsep.join([str(tmp_path / "site"),
                                           os.environ.get("PYTHONPATH", "")]))
    result = run_cli("run", path, "-o", tmp_path / "out", "-j", str(jobs), env=env)
    assert result.returncode == 1 and "Traceback" not in result.stderr, result.stderr
    manifest = json.loads((tmp_path / "out" / "small" / "manifest.json").read_text())
    status = {r["run_id"].split("--")[0]: r["status"] for r in manifest["runs"]}
    assert status == {"pi": "ok", "slow": "ok", "designed": "failed", "fine": "ok"}
    (reason,) = [r["reason"] for r in manifest["runs"] if r["status"] == "failed"]
    assert "model 'broken' could not be built: ValueError: no table here" in reason
    assert log.read_text().split() == ["model", "design"]  # fine's, once each
    assert "model broken" in result.stderr or "model broken" in result.stdout


def test_truncated_trace_or_record_reruns_that_run(results_copy, tmp_path):
    study = write_study(tmp_path / "small.toml", small_study())
    truncate(results_copy / "traces" / "pi--step--seed1.parquet")
    truncate(results_copy / "runs" / "slow--step--seed0.json")
    messages = []
    code = run_study(study, results_copy.parent,
                     progress=lambda m, done=None, total=None: messages.append(m))
    assert code == 0
    assert "2 runs to do (2 already complete or failed before running)" in messages
    assert any("pi--step--seed1: ok" in m for m in messages)
    assert any("slow--step--seed0: ok" in m for m in messages)
    pq.read_table(results_copy / "traces" / "pi--step--seed1.parquet")
    json.loads((results_copy / "runs" / "slow--step--seed0.json").read_text())


# -- a full disk --------------------------------------------------------------------------------

@pytest.fixture
def small_disk(tmp_path):
    """A 16 MiB tmpfs (skipped where it cannot be mounted: not root, or no CAP_SYS_ADMIN)."""
    mount = tmp_path / "disk"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=16m", "tmpfs", str(mount)],
                          capture_output=True)
    if done.returncode != 0:
        pytest.skip("cannot mount a tmpfs here")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


def fill(disk: Path) -> None:
    """Write until the disk refuses even one more byte."""
    fd = os.open(disk / "filler", os.O_WRONLY | os.O_CREAT)
    try:
        for chunk in (1 << 20, 1 << 12, 1):
            try:
                while True:
                    os.write(fd, b"\0" * chunk)
            except OSError as exc:
                assert exc.errno == errno.ENOSPC
    finally:
        os.close(fd)


def test_full_disk_fails_with_one_line_and_keeps_results(small_disk, tmp_path):
    study = write_study(tmp_path / "small.toml", small_study())
    assert run_cli("run", study, "-o", small_disk).returncode == 0
    before = tree_digest(small_disk / "small")
    fill(small_disk)
    start = time.monotonic()
    result = run_cli("run", study, "-o", small_disk, "--force", timeout=300)
    elapsed = time.monotonic() - start
    line = one_line_error(result, 1)
    assert "No space left on device" in line and str(small_disk / "small") in line
    assert tree_digest(small_disk / "small") == before
    assert not [p for p in (small_disk / "small").rglob("*") if is_temp_name(p.name)]
    print(f"full disk: failed in {elapsed:.1f} s")


def test_disk_filling_while_the_recording_is_written_fails_in_bounded_time(small_disk,
                                                                           result_dir):
    result = small_disk / "small"
    shutil.copytree(result_dir, result)
    old = (result / "recording.rrd").read_bytes()
    fill(small_disk)
    script = ("import sys\nfrom acstudy.traces import write_recording\n"
              "try:\n    write_recording(sys.argv[1])\n"
              "except OSError as exc:\n    print(exc.errno, exc.filename)\n")
    start = time.monotonic()
    done = subprocess.run([sys.executable, "-c", script, str(result)], capture_output=True,
                          text=True, timeout=120)
    elapsed = time.monotonic() - start
    assert done.stdout.split() == [str(errno.ENOSPC), str(result / "recording.rrd")], \
        done.stdout + done.stderr
    assert (result / "recording.rrd").read_bytes() == old
    assert not [p for p in result.rglob("*") if is_temp_name(p.name)]
    print(f"recording on a full disk: OSError after {elapsed:.1f} s")


def test_write_error_stops_the_study_with_one_line(results_copy, tmp_path, monkeypatch,
                                                   capsys):
    """Without a tmpfs: every fsync fails as on a full disk."""
    study = write_study(tmp_path / "small.toml", small_study())
    before = tree_digest(results_copy)

    def no_space(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    monkeypatch.setattr(os, "fsync", no_space)
    code = cli.main(["run", str(study), "-o", str(results_copy.parent), "--force"])
    err = capsys.readouterr().err
    assert code == 1, err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1].endswith(": cannot write: No space left on device")
    assert tree_digest(results_copy) == before


# -- processes ------------------------------------------------------------------------------------

def worker_pids(pid: int) -> list[int]:
    return [c for c in children(pid) if "spawn_main" in cmdline(c)]


@pytest.mark.slow
def test_killed_worker_fails_only_its_run(tmp_path):
    study = long_study(tmp_path)
    out = tmp_path / "out"
    process = subprocess.Popen([sys.executable, "-m", "acstudy.cli", "run", str(study), "-o",
                                str(out), "-j", "2"], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    wait_for(lambda: len(worker_pids(process.pid)) == 2, 120)
    runs = out / "small" / "runs"
    wait_for(lambda: runs.is_dir() and len(list(runs.glob("*.json"))) >= 1, 300)
    victim = worker_pids(process.pid)[0]
    os.kill(victim, signal.SIGKILL)
    killed = time.monotonic()
    _, err = process.communicate(timeout=600)
    assert process.returncode == 1, err
    assert "Traceback" not in err
    manifest = json.loads((out / "small" / "manifest.json").read_text())
    failed = [r for r in manifest["runs"] if r["status"] == "failed"]
    assert len(manifest["runs"]) == 8 and len(failed) == 1, manifest["runs"]
    assert "WorkerDied" in failed[0]["reason"] and "signal 9" in failed[0]["reason"]
    print(f"-j 2 with a killed worker: 7 of 8 runs ok, study ended "
          f"{time.monotonic() - killed:.1f} s after the kill")
    result = run_cli("run", study, "-o", out, "-j", "2")  # a rerun repairs it
    assert result.returncode == 0, result.stderr
    assert "1 run to do" in result.stderr


MARKING = """
    import os

    from acstudy import hookimpl
    from acstudy_control.hold import Hold

    class Marking(Hold):
        def __init__(self, params, context):
            super().__init__(params, context)
            with open(os.environ["ACSTUDY_TEST_LOG"], "a") as log:
                log.write(f"{os.getpid()}\\n")

    @hookimpl
    def acstudy_register_controllers(register):
        register("marking", Marking)
"""


def test_workers_exit_when_the_main_process_is_killed(tmp_path):
    make_distribution(tmp_path / "site", "marking-plugin", {"marking_plugin": MARKING},
                      {"marking": "marking_plugin"})
    data = small_study()
    data["controllers"] = {"marking": {"plugin": "marking"}}
    data["scenarios"]["step"].update(duration=2000.0, sample_time=0.005)
    study = write_study(tmp_path / "study.toml", data)
    log = tmp_path / "log"
    env = dict(os.environ, ACSTUDY_TEST_LOG=str(log),
               PYTHONPATH=os.pathsep.join([str(tmp_path / "site"),
                                           os.environ.get("PYTHONPATH", "")]))
    process = subprocess.Popen([sys.executable, "-m", "acstudy.cli", "run", str(study), "-o",
                                str(tmp_path / "out"), "-j", "2"], stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL, start_new_session=True, env=env)
    try:  # both workers are running a run (they built its controller)
        wait_for(lambda: log.is_file() and len(set(log.read_text().split())
                                               - {str(process.pid)}) == 2, 180)
        spawned = children(process.pid)  # the workers and the resource tracker
        assert len(spawned) == 3, [cmdline(pid) for pid in spawned]
        process.kill()
        process.wait()
        elapsed = wait_for(lambda: not any(alive(pid) for pid in spawned), 10)
        print(f"orphaned workers gone {elapsed:.2f} s after SIGKILL of the main process")
    finally:  # whatever is left of the process group
        try:
            os.killpg(process.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def test_second_run_into_one_directory_is_refused(results_copy, tmp_path):
    study = write_study(tmp_path / "small.toml", small_study())
    before = tree_digest(results_copy)
    with lock_results(results_copy):
        result = run_cli("run", study, "-o", results_copy.parent, "--force")
        report = run_cli("report", results_copy)
    line = one_line_error(result, 2)
    assert line.startswith(f"{results_copy}: in use by another acstudy process (pid {os.getpid()})")
    assert one_line_error(report, 2) == line
    assert tree_digest(results_copy) == before
    assert run_cli("report", results_copy).returncode == 0  # released with the holder


def test_a_killed_holder_leaves_no_lock(tmp_path):
    directory = tmp_path / "out" / "small"
    holder = subprocess.Popen([sys.executable, "-c",
                               "import sys, time\nfrom acstudy.results import lock_results\n"
                               "with lock_results(sys.argv[1]):\n    print(flush=True)\n"
                               "    time.sleep(600)\n", str(directory)],
                              stdout=subprocess.PIPE, text=True)
    holder.stdout.readline()
    with pytest.raises(Exception, match="in use by another acstudy process"):
        with lock_results(directory):
            pass
    holder.kill()
    holder.wait()
    with lock_results(directory):
        pass


# -- interrupted writes ---------------------------------------------------------------------------

def test_rerun_removes_only_stale_temporaries(results_copy, tmp_path):
    study = write_study(tmp_path / "small.toml", small_study())
    stale = [results_copy / ".recording.rrd.k2x_9abc.tmp",
             results_copy / "traces" / ".pi--step--seed0.parquet.0a1b2c3d.tmp",
             results_copy / "cache" / "models" / ".grid-0123.abcdefgh.tmp"]
    for path in stale[:2]:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"partial")
    stale[2].mkdir(parents=True)
    (stale[2] / "grid.npz").write_bytes(b"partial")
    kept = [results_copy / "notes.tmp", results_copy / ".hidden",
            results_copy / "traces" / ".x.parquet.short.tmp"]
    for path in kept:
        path.write_bytes(b"mine")
    messages = []
    assert run_study(study, results_copy.parent,
                     progress=lambda m, done=None, total=None: messages.append(m)) == 0
    assert "removed 3 temporary files left by an interrupted run" in messages
    assert not any(path.exists() for path in stale)
    assert all(path.read_bytes() == b"mine" for path in kept)


def test_atomic_writes_leave_the_old_file_or_the_new(tmp_path):
    target = tmp_path / "a.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("killed")
    assert target.read_text() == "old" and os.listdir(tmp_path) == ["a.txt"]
    directory = tmp_path / "model"
    for content in ("first", "second"):
        with atomic_directory(directory) as tmp:
            (tmp / "x").write_text(content)
    assert (directory / "x").read_text() == "second"
    assert sorted(os.listdir(tmp_path)) == ["a.txt", "model"]
    assert remove_stale_temps(tmp_path) == []


def test_declaration_is_written_with_the_results(results_copy, tmp_path, monkeypatch):
    """A study that stops before its summary leaves study.toml as the results it describes."""
    import acstudy.execute
    data = small_study()
    data["run"] = {"seeds": [0, 1, 7]}
    study = write_study(tmp_path / "small.toml", data)
    before = (results_copy / "study.toml").read_text()

    def crash(task, memo=None):
        raise KeyboardInterrupt
    monkeypatch.setattr(acstudy.execute, "execute_run", crash)
    with pytest.raises(KeyboardInterrupt):
        run_study(study, results_copy.parent)
    assert (results_copy / "study.toml").read_text() == before
    assert tomllib.loads(before)["run"]["seeds"] == [0, 1]


@pytest.mark.parametrize("umask", [0o022, 0o077])
def test_result_files_follow_the_umask(tmp_path, umask):
    study = write_study(tmp_path / "small.toml", small_study(run={"seeds": [0]}))
    done = subprocess.run([sys.executable, "-m", "acstudy.cli", "run", str(study), "-o",
                           str(tmp_path / "out")], capture_output=True, text=True,
                          preexec_fn=lambda: os.umask(umask))
    assert done.returncode == 0, done.stderr
    result = tmp_path / "out" / "small"
    files = [p for p in result.rglob("*") if p.is_file() and p.name != ".lock"]
    assert {"manifest.json", "recording.rrd", "report.md", "pi--step--seed0.parquet"} <= \
        {p.name for p in files}
    assert {oct(stat.S_IMODE(p.stat().st_mode)) for p in files} == {oct(0o666 & ~umask)}


# -- acstudy report on what is not a complete result ------------------------------------------

def _damage(result: Path, case: str) -> Path:
    manifest = result / "manifest.json"
    if case == "missing directory":
        return result.parent / "nothing-here"
    if case == "a file":
        return manifest
    if case == "not a result directory":
        (result.parent / "empty").mkdir()
        return result.parent / "empty"
    if case == "truncated manifest":
        truncate(manifest)
    elif case == "{} manifest":
        manifest.write_text("{}")
    elif case == "list manifest":
        manifest.write_text("[1, 2]")
    elif case == "run without a status":
        data = json.loads(manifest.read_text())
        del data["runs"][1]["status"]
        manifest.write_text(json.dumps(data))
    elif case == "truncated metrics":
        truncate(result / "metrics.parquet")
    elif case == "truncated trace":
        truncate(result / "traces" / "slow--step--seed1.parquet")
    elif case == "missing trace":
        (result / "traces" / "slow--step--seed1.parquet").unlink()
    return result


@pytest.mark.parametrize("case, expected", [
    ("missing directory", "nothing-here: no such directory"),
    ("a file", "manifest.json: not a directory"),
    ("not a result directory", "empty/manifest.json: no manifest, not a study result directory"),
    ("truncated manifest", "manifest.json: unreadable (damaged or truncated)"),
    ("{} manifest", "manifest.json: study: expected a str, found nothing"),
    ("list manifest", "manifest.json: expected a JSON object, found list"),
    ("run without a status", "manifest.json: runs[1].status: expected a str"),
    ("truncated metrics", "metrics.parquet: unreadable (damaged or truncated)"),
    ("truncated trace", "slow--step--seed1.parquet: unreadable trace of run 'slow--step--seed1'"),
    ("missing trace", "slow--step--seed1.parquet: trace of run 'slow--step--seed1' is missing"),
])
def test_report_on_damaged_results_is_one_line(results_copy, case, expected, capsys):
    target = _damage(results_copy, case)
    before = (results_copy / "report.md").read_bytes()
    code = cli.main(["report", str(target)])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert expected in err, err
    assert (results_copy / "report.md").read_bytes() == before
    assert not (results_copy.parent / "nothing-here").exists()


def test_report_rebuilds_from_intact_results(results_copy):
    (results_copy / "report.md").unlink()
    shutil.rmtree(results_copy / "figures")
    assert one_line_error(run_cli("report", results_copy / "nothing"), 2).endswith(
        "nothing: no such directory")
    done = run_cli("report", results_copy)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == str(results_copy / "report.md")
    assert "4 runs, 4 ok, 0 failed." in (results_copy / "report.md").read_text()
    assert len(list((results_copy / "figures").glob("*.png"))) >= 2
    metrics = pd.read_parquet(results_copy / "metrics.parquet")
    assert set(metrics["run_id"]) == {"pi--step--seed0", "pi--step--seed1",
                                      "slow--step--seed0", "slow--step--seed1"}
