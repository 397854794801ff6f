"""What ``acstudy run`` shows: plain lines with elapsed times on a pipe, the rich live display
on a terminal, and every failed run's reason with a summary line at the end."""

import copy
import fcntl
import io
import os
import pty
import re
import struct
import subprocess
import sys
import termios
from pathlib import Path

import pytest
from conftest import small_study, write_study
from rich.console import Console

from acstudy import progress
from acstudy.progress import Event, LiveDisplay, PlainDisplay, outcome_lines
from acstudy.runner import run_study

ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")
TIME = r"\[\s*(\d+\.\d) s\] "
DURATION = r"(\d\.\d s|\d+ s|\d+\.\d min)"  # acstudy.progress.duration: 8.1 s, 12 s, 3.5 min
UNTRIMMABLE = "cannot trim the initial point"
TIMED_OUT = "wall-time limit of 1e-09 s exceeded"


@pytest.fixture
def failing_study(tmp_path):
    """pi and slow on three scenarios: step runs, untrimmable fails at the design (its
    initial point asks for two trim targets on a one-input plant), timed-out fails in the
    run (a wall-time limit of 1 ns)."""
    data = small_study(run={"seeds": [0]})
    step = data["scenarios"]["step"]
    data["scenarios"]["untrimmable"] = copy.deepcopy(step) | {"initial": {"y": 0.0, "u": 0.0}}
    data["scenarios"]["timed-out"] = copy.deepcopy(step) | {"wall_time_limit": 1e-9}
    return write_study(tmp_path / "small.toml", data)


class Clock:
    """A time.monotonic() that moves only when told."""

    def __init__(self):
        self.now = 1000.0

    def __call__(self):
        return self.now


@pytest.fixture
def clock(monkeypatch):
    clock = Clock()
    monkeypatch.setattr(progress.time, "monotonic", clock)
    return clock


def test_plain_lines_on_a_pipe_show_designs_runs_and_failures(failing_study, tmp_path):
    """FORCE_COLOR (set by some CI) colours a terminal; a pipe still gets plain lines."""
    done = subprocess.run([sys.executable, "-m", "acstudy.cli", "run", str(failing_study),
                           "-o", str(tmp_path / "out")], capture_output=True, text=True,
                          cwd=tmp_path, env=dict(os.environ, FORCE_COLOR="1"))
    assert done.returncode == 1, done.stderr
    err = done.stderr
    assert "\x1b[" not in err and "cli.py:" not in err and "[bold" not in err
    lines = err.splitlines()
    timed = [(float(m.group(1)), line[m.end():]) for line in lines
             if (m := re.match(TIME, line))]
    times = [t for t, _ in timed]
    assert times == sorted(times) and times[0] >= 0.0
    text = {message: t for t, message in timed}
    # a design: its reported time is the time between its two lines (each rounded to 0.1 s)
    start = text["controller pi for step: designing"]
    [(message, designed)] = [(m, t) for m, t in text.items()
                             if m.startswith("controller pi for step: designed in ")]
    took = float(re.fullmatch(r"controller pi for step: designed in (\d+\.\d) s", message)[1])
    assert took <= designed - start + 0.15
    assert any(m.startswith("controller slow for untrimmable: failed after ")
               and UNTRIMMABLE in m for m in text)
    assert "4 runs to do (2 already complete or failed before running)" in text
    for run_id in ("pi--step--seed0", "slow--step--seed0"):
        assert text[f"run {run_id}: started"] <= next(
            t for m, t in text.items() if re.match(rf"run {run_id}: ok in {DURATION} \[\d/4, ", m))
    assert any(m.startswith("run pi--timed-out--seed0: failed after ") and f"({TIMED_OUT})" in m
               for m in text)
    # the end: one line per failed run (design failures too), then the summary
    tail = lines[-5:]
    assert tail[:4] == [f"failed pi--untrimmable--seed0: {tail[0].split(': ', 1)[1]}",
                        f"failed slow--untrimmable--seed0: {tail[1].split(': ', 1)[1]}",
                        f"failed pi--timed-out--seed0: {TIMED_OUT}",
                        f"failed slow--timed-out--seed0: {TIMED_OUT}"]
    assert UNTRIMMABLE in tail[0] and UNTRIMMABLE in tail[1]
    assert tail[4] == "6 runs: 2 ok, 4 failed; report: out/small/report.md"
    assert (tmp_path / "out" / "small" / "report.md").is_file()


def test_live_display_on_a_terminal_shows_designs_and_runs(failing_study, tmp_path):
    file = io.StringIO()
    console = Console(file=file, force_terminal=True, width=120, color_system="standard")
    display = LiveDisplay(console)
    with display:
        code = run_study(failing_study, tmp_path / "out", progress=display)
    from acstudy.api import load
    display.finish(load(tmp_path / "out" / "small"))
    assert code == 1
    screen = ANSI.sub("", file.getvalue())
    assert "cli.py:" not in screen
    spinner = r"[⠋⠙⠹⠸⠼⠴⠦⠧⠇⠏] "
    assert re.search(spinner + r"controller pi for step +\d+\.\d s", screen)  # while designing
    assert re.search(spinner + r"pi--step--seed0 +\d+\.\d s", screen)  # while running
    assert re.search(r"✓ controller pi for step: designed in \d+\.\d s", screen)
    assert re.search(r"✗ controller pi for untrimmable: failed after \d+\.\d s", screen)
    assert re.search(rf"✓ run pi--step--seed0: ok in {DURATION}\n", screen)
    assert re.search(rf"✗ run slow--timed-out--seed0: failed after \d+\.\d s \({TIMED_OUT}\)",
                     screen)
    assert re.search(r"runs ━+ 4/4 2 failed 0 running", screen)
    assert f"failed slow--timed-out--seed0: {TIMED_OUT}" in screen
    assert screen.rstrip().endswith("report.md")


def test_acstudy_run_on_a_pseudo_terminal_is_live(failing_study, tmp_path):
    leader, follower = pty.openpty()
    fcntl.ioctl(follower, termios.TIOCSWINSZ, struct.pack("HHHH", 30, 120, 0, 0))
    env = {k: v for k, v in os.environ.items() if k not in ("NO_COLOR", "TERM")}
    process = subprocess.Popen([sys.executable, "-m", "acstudy.cli", "run", str(failing_study),
                                "-o", str(tmp_path / "out")], stdin=subprocess.DEVNULL,
                               stdout=follower, stderr=follower, env=env | {"TERM": "xterm"})
    os.close(follower)
    chunks = []
    while True:
        try:
            chunk = os.read(leader, 65536)
        except OSError:  # EIO: the child closed the terminal
            break
        if not chunk:
            break
        chunks.append(chunk)
    os.close(leader)
    assert process.wait(timeout=120) == 1
    screen = ANSI.sub("", b"".join(chunks).decode("utf-8", "replace"))
    assert re.search(r"✓ controller pi for step: designed in \d+\.\d s", screen)
    assert re.search(r"runs ━+ \d/4", screen)
    assert "✗ run pi--timed-out--seed0: failed after" in screen
    assert f"failed pi--timed-out--seed0: {TIMED_OUT}" in screen
    assert "6 runs: 2 ok, 4 failed" in screen


def test_live_display_counts_elapsed_and_time_left(clock):
    """A design in progress shows its elapsed time; with 4 runs to do, one done and 2.5 s
    since the runs began, 3 x 2.5 s = 7.5 s are left."""
    file = io.StringIO()
    console = Console(file=file, width=100, color_system=None)
    display = LiveDisplay(console)
    display(Event("controller h for s: designing", "step-started", name="controller h for s"))
    clock.now += 8.14
    console.print(display._render())
    assert re.search(r"controller h for s +8\.1 s", file.getvalue())
    display(Event("4 runs to do (0 ...)", "runs-started", total=4, parallel=1, starts=True))
    display(Event("run a: started", "run-started", run_id="a"))
    clock.now += 2.0
    display(Event("run a: ok [..]", "run-done", run_id="a", status="ok", reason=None,
                  seconds=2.0, done=1, failed=0, total=4))
    display(Event("run b: started", "run-started", run_id="b"))
    clock.now += 0.5
    file.truncate(0)
    console.print(display._render())
    shown = file.getvalue()
    assert "1/4 0 failed 1 running about 7.5 s left" in shown  # 2.5 s per finished run x 3
    assert re.search(r"b +0\.5 s", shown)


def test_plain_line_has_the_elapsed_time_and_the_first_line_only(clock):
    file = io.StringIO()
    display = PlainDisplay(file)
    clock.now += 12.34
    display("run x: failed (ValueError: bad\n  File ...)")
    assert file.getvalue() == "[  12.3 s] run x: failed (ValueError: bad\n"


def test_outcome_names_every_failed_run_by_the_first_line_of_its_reason(tmp_path):
    class Stored:
        directory = tmp_path / "small"
        runs = [1, 2, 3]
        failed = {"pi--a--seed0": "ValueError: bad\nTraceback tail", "pi--b--seed0": "timeout"}
    assert outcome_lines(Stored) == ["failed pi--a--seed0: ValueError: bad",
                                     "failed pi--b--seed0: timeout",
                                     f"3 runs: 1 ok, 2 failed; report: "
                                     f"{Path(tmp_path / 'small' / 'report.md')}"]
