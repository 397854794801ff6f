"""Opening a study's recording: the native Rerun viewer, or the Rerun web viewer served on
localhost (for remote and display-less machines).

The viewer is the ``rerun`` executable shipped inside the installed rerun-sdk, started
directly: no Python interpreter is involved, so no ``rerun.py`` in the working directory (or
anything else on a search path) can be imported in its place.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from urllib.parse import quote

from acstudy.traces import RECORDING_FILE

WEB_PORT = 9090  # Rerun's default web-viewer port; the gRPC data port is the next one
HOST = "127.0.0.1"
START_TIMEOUT = 60.0  # s to wait for the web viewer's ports to open


def rerun_command() -> list[str]:
    """The command line of the Rerun CLI/viewer executable shipped with the installed
    rerun-sdk (inside its ``rerun_cli`` package)."""
    import rerun_cli

    folder = Path(rerun_cli.__file__).parent
    suffix = ".exe" if sys.platform.startswith("win") else ""
    bundle = folder / "Rerun.app" / "Contents" / "MacOS" / "Rerun"
    binary = bundle if sys.platform == "darwin" and bundle.exists() else folder / f"rerun{suffix}"
    if not binary.is_file():
        raise FileNotFoundError(f"{binary}: the Rerun viewer executable of rerun-sdk is missing")
    return [str(binary)]


def recording_path(path_or_dir: Path) -> Path:
    """The recording file given itself or its study result directory."""
    path = Path(path_or_dir)
    if path.is_dir():
        path = path / RECORDING_FILE
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: no Rerun recording (run the study, or build it with write_recording)"
        )
    return path


def viewer_command(path_or_dir: Path) -> list[str]:
    """The command line that opens the native Rerun viewer on a recording or result directory."""
    return [*rerun_command(), str(recording_path(path_or_dir))]


def web_command(path_or_dir: Path, port: int = WEB_PORT) -> list[str]:
    """The command line that serves a recording to the Rerun web viewer on localhost: the
    viewer's page on ``port``, the recording's data (gRPC) on ``port + 1``."""
    return [*rerun_command(), "--serve-web", "--bind", HOST, "--web-viewer-port", str(port),
            "--port", str(port + 1), str(recording_path(path_or_dir))]


def web_url(port: int = WEB_PORT) -> str:
    """The web viewer's address, with the recording's data address in it."""
    data = f"rerun+http://{HOST}:{port + 1}/proxy"
    return f"http://{HOST}:{port}/?url={quote(data, safe='')}"


def has_display() -> bool:
    """Whether a native window can open: always on macOS and Windows, else with an X11 or
    Wayland display."""
    if sys.platform == "darwin" or sys.platform.startswith("win"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class NoDisplayError(RuntimeError):
    """The native viewer cannot open on this machine."""


def view(path_or_dir: Path) -> int:
    """Open the native Rerun viewer on a recording (or a result directory's); waits for it to
    close and returns its exit code."""
    command = viewer_command(path_or_dir)
    if not has_display():
        raise NoDisplayError(
            "no display (DISPLAY and WAYLAND_DISPLAY are unset): the native viewer cannot open "
            "here; use `acstudy view --web` to serve the web viewer on localhost"
        )
    return subprocess.run(command, check=False).returncode


def _port_open(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.settimeout(0.5)
        return sock.connect_ex((HOST, port)) == 0


def _port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        try:
            sock.bind((HOST, port))
        except OSError:
            return False
        return True


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def serve_web(path_or_dir: Path, port: int = WEB_PORT, announce=print) -> int:
    """Serve a recording to the Rerun web viewer on localhost until interrupted (Ctrl-C);
    ``announce`` gets the viewer's URL once both ports answer. Returns 0 after Ctrl-C, else
    the server's exit code (1 if it did not come up)."""
    command = web_command(path_or_dir, port)
    busy = [p for p in (port, port + 1) if not _port_free(p)]
    if busy:
        raise OSError(f"port {busy[0]} on {HOST} is in use: choose others with --port N "
                      f"(the web viewer takes N and N+1)")
    log = tempfile.TemporaryFile()  # the server's log, for the reason it stopped
    server = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT)
    previous = signal.signal(signal.SIGTERM, _interrupt)  # `kill` stops the server too
    try:
        deadline = time.monotonic() + START_TIMEOUT
        while not (_port_open(port) and _port_open(port + 1)):
            if server.poll() is not None:
                log.seek(0)
                error = log.read().decode(errors="replace").strip().splitlines()
                raise RuntimeError("the Rerun web viewer did not start: "
                                   + (error[-1] if error else f"exit code {server.returncode}"))
            if time.monotonic() > deadline:
                raise RuntimeError(f"the Rerun web viewer did not open ports {port} and "
                                   f"{port + 1} within {START_TIMEOUT:g} s")
            time.sleep(0.1)
        announce(web_url(port))
        return server.wait()
    except KeyboardInterrupt:
        return 0
    finally:
        signal.signal(signal.SIGTERM, previous)
        if server.poll() is None:
            server.terminate()
            try:
                server.wait(timeout=10)
            except subprocess.TimeoutExpired:
                server.kill()
                server.wait()
        log.close()
