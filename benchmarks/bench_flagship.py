"""Wall time of the flagship study, studies/comparison.toml, with -j 2 (printed, not asserted).

- cold: an empty results directory and an empty design cache ($ACSTUDY_DESIGN_CACHE pointing
  at a new temporary folder): every design model and controller design is made (the compiled
  plant libraries stay in the machine's cache);
- warm: a second, empty results directory with the design cache the cold run filled: nothing
  is designed, every run is simulated again;
- rerun: the warm results directory again: every run is complete, only the tables, the report
  and the recording are rewritten.

Each is one `acstudy run` process; its wall time and the CPU time of it and its workers are
printed with the load average (wall above cpu / 2 means the two workers waited for a core).

    python benchmarks/bench_flagship.py [--warm-only] [--out DIR]

--warm-only skips the cold run and uses the design cache acstudy uses by default (the user's
shared cache), so it is warm only once that cache holds the study's designs.
"""

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from timing import print_load  # noqa: E402

STUDY = ROOT / "studies" / "comparison.toml"


def run(label: str, out: Path, env: dict[str, str]) -> None:
    """One `acstudy run STUDY -j 2 -o OUT`, timed."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    wall = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "acstudy.cli", "run", str(STUDY), "-j", "2",
                           "-o", str(out)], env=env, capture_output=True, text=True)
    wall = time.perf_counter() - wall
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    summary = (done.stderr.strip().splitlines() or ["(no output)"])[-1]  # acstudy's last line
    print(f"{label}: {wall:7.1f} s wall, {cpu:7.1f} s cpu (exit {done.returncode}): {summary}")
    if done.returncode not in (0, 1):
        sys.exit(f"acstudy run failed:\n{done.stderr.strip()}")
    print_load()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--warm-only", action="store_true",
                        help="skip the cold run; use the default design cache")
    parser.add_argument("--out", type=Path, help="results root (default: a temporary folder)")
    args = parser.parse_args()
    print_load()
    with tempfile.TemporaryDirectory() as tmp:
        root = args.out or Path(tmp)
        env = dict(os.environ)
        if not args.warm_only:
            env["ACSTUDY_DESIGN_CACHE"] = str(root / "designs")
            run("cold (empty results and design cache)", root / "cold", env)
        run("warm (empty results, designs cached)", root / "warm", env)
        run("rerun (every run complete)", root / "warm", env)


if __name__ == "__main__":
    main()
