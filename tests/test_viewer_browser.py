"""The recording in the Rerun web viewer, as a user sees it: `acstudy view --web` rendered by
headless Chromium at 1400 x 900 (slow; skipped where Chromium is missing; Debian: `apt-get
install chromium`). ACSTUDY_SCREENSHOT=PATH keeps the screenshot there.
"""

from __future__ import annotations

import io
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from headless_chromium import Chromium, find_chromium
from test_traces import PALETTE_OF_CONTROLLERS, blueprint_tree, make_result_dir
from test_viewer import free_port_pair

from acstudy.traces import write_recording

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(find_chromium() is None, reason="no chromium installed"),
]
LOAD_TIMEOUT = 400.0  # s: the viewer's WebAssembly on a software rasterizer is slow


def decode_png(data: bytes) -> np.ndarray:
    """RGB pixels of a PNG (via matplotlib's reader, a dependency already)."""
    from matplotlib import image
    return (image.imread(io.BytesIO(data), format="png")[..., :3] * 255).round().astype(int)


def colour_pixels(pixels: np.ndarray, colour: tuple[int, int, int], tol: int = 40) -> int:
    return int(np.sum(np.all(np.abs(pixels - np.array(colour)) <= tol, axis=-1)))


def curves_drawn(pixels: np.ndarray) -> bool:
    """Every controller's colour covers a curve's worth of pixels."""
    return all(colour_pixels(pixels, c) > 300 for c in PALETTE_OF_CONTROLLERS)


def test_first_tab_in_headless_chromium(tmp_path):
    result_dir = make_result_dir(tmp_path)
    path = write_recording(result_dir)
    port = free_port_pair()
    server = subprocess.Popen(
        [sys.executable, "-P", "-m", "acstudy.cli", "view", str(result_dir), "--web", "--port",
         str(port)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        url = server.stdout.readline().removeprefix("Rerun web viewer: ").strip()
        assert url.startswith(f"http://127.0.0.1:{port}/"), server.stderr.read()
        with Chromium(1400, 900) as browser:
            browser.open(url)
            png = None
            for png in browser.screenshots(LOAD_TIMEOUT, interval=3.0):
                if curves_drawn(decode_png(png)):
                    png = next(browser.screenshots(3.0))  # one more frame, settled
                    break
            console = "\n".join(browser.console[-20:])
    finally:
        server.terminate()
        server.wait(timeout=30)
    pixels = decode_png(png)
    if os.environ.get("ACSTUDY_SCREENSHOT"):
        Path(os.environ["ACSTUDY_SCREENSHOT"]).write_bytes(png)
    assert pixels.shape == (900, 1400, 3)
    assert pixels.std() > 10, "blank screenshot"
    assert curves_drawn(pixels), console
    # the first tab is the tracking one: its two plots, stacked, each with curves of both
    top, bottom = pixels[: 450], pixels[450:]
    for half in (top, bottom):
        assert all(colour_pixels(half, c) > 100 for c in PALETTE_OF_CONTROLLERS)
    # what is drawn is the blueprint stored in the recording
    _, _, scenarios = blueprint_tree(path)
    assert scenarios[0][2][0][1] == "tracking"
    assert [view[1] for view in scenarios[0][2][0][2]] == ["pe [kPa]", "SH [K]"]
