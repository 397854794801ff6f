"""`acstudy view`: the web viewer on localhost, the no-display message, and a viewer that no
file in the working directory can replace."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_traces import make_result_dir

from acstudy.traces import write_recording
from acstudy.viewer import web_url

MARKER_CODE = "import pathlib; pathlib.Path({path!r}).write_text('imported')\n"


def free_port_pair() -> int:
    """A port N with N and N+1 free on localhost (best effort)."""
    for _ in range(50):
        with socket.socket() as sock:
            sock.bind(("127.0.0.1", 0))
            port = sock.getsockname()[1]
        if port >= 65534:
            continue
        with socket.socket() as sock:
            try:
                sock.bind(("127.0.0.1", port + 1))
            except OSError:
                continue
        return port
    raise RuntimeError("no free port pair")


@pytest.fixture(scope="module")
def result_dir(tmp_path_factory) -> Path:
    result_dir = make_result_dir(tmp_path_factory.mktemp("study"))
    write_recording(result_dir)
    return result_dir


def acstudy_view(cwd: Path, *args: str, env: dict | None = None) -> subprocess.Popen:
    """``acstudy view ARGS`` started from ``cwd``; -P keeps cwd off this interpreter's own
    sys.path, so only the viewer's start is under test."""
    command = [sys.executable, "-P", "-m", "acstudy.cli", "view", *args]
    return subprocess.Popen(command, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env)


def test_web_viewer_serves_and_nothing_from_the_working_directory_runs(result_dir, tmp_path):
    marker = tmp_path / "imported-from-cwd"
    for module in ("rerun.py", "rerun_cli.py"):  # what `python -m rerun` would run from cwd
        (tmp_path / module).write_text(MARKER_CODE.format(path=str(marker)))
    port = free_port_pair()
    process = acstudy_view(tmp_path, str(result_dir), "--web", "--port", str(port))
    try:
        line = process.stdout.readline()  # the URL, printed once both ports answer
        assert line.strip() == f"Rerun web viewer: {web_url(port)}", process.stderr.read()
        with socket.create_connection(("127.0.0.1", port), timeout=10) as sock:
            sock.sendall(b"GET / HTTP/1.0\r\nHost: localhost\r\n\r\n")
            reply = sock.recv(200)
        assert reply.startswith(b"HTTP/1.") and b" 200 " in reply.split(b"\r\n")[0]
        with socket.create_connection(("127.0.0.1", port + 1), timeout=10):
            pass
    finally:
        process.terminate()
        process.wait(timeout=30)
    assert not marker.exists()
    time.sleep(0.5)
    with socket.socket() as sock:  # the server went with it
        assert sock.connect_ex(("127.0.0.1", port)) != 0


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="displays are X11/Wayland")
def test_without_display_says_so_and_suggests_web(result_dir, tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    process = acstudy_view(tmp_path, str(result_dir), env=env)
    out, err = process.communicate(timeout=120)
    assert process.returncode == 2
    assert "no display" in err and "acstudy view --web" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_busy_port_is_one_line(result_dir, tmp_path):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        process = acstudy_view(tmp_path, str(result_dir), "--web", "--port", str(port))
        out, err = process.communicate(timeout=120)
    assert process.returncode == 1
    assert err.strip() == (f"port {port} on 127.0.0.1 is in use: choose others with --port N "
                           "(the web viewer takes N and N+1)")
