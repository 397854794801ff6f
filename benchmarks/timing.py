"""Shared by the benchmark scripts: timing of one call and the machine's load."""

from __future__ import annotations

import os
import time


def timed(run):
    """(result, wall s, cpu s) of ``run()``."""
    wall, cpu = time.perf_counter(), time.process_time()
    result = run()
    return result, time.perf_counter() - wall, time.process_time() - cpu


def print_load() -> None:
    """The load average: wall times above the cpu times mean this process waited for a core."""
    load = os.getloadavg()
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} CPUs")
