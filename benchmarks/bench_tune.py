"""`acstudy tune` wall time (printed, not asserted): per evaluation and for a whole family.

1. studies/lti-tune.toml: the PI's four gains, 40 evaluations of one 600 s run each (the
   quadruple tank), in this process, with -j 2 (one pool of workers for the whole tuning) and
   with --scheduler local:2 (one cluster for the whole tuning).
2. With --vcc: the PI of studies/paper-global-tracking.toml on the A/C plant, its two loops'
   tau_c free, on a 300 s training step of pe (5 + 5 evaluations: two generations), in this
   process (the first use on a machine also compiles the plant's C library: run it twice to see
   the warm figure).

    python benchmarks/bench_tune.py [--vcc] [--out DIR]
"""

import argparse
import sys
import tempfile
import tomllib
from pathlib import Path

import tomli_w

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import acstudy  # noqa: E402
from timing import print_load, timed  # noqa: E402


def report(label: str, tuning, wall: float, cpu: float) -> None:
    evaluations = sum(t.evaluations for t in tuning.tuned.values())
    print(f"{label}: {evaluations} evaluations in {wall:.1f} s wall ({cpu:.1f} s cpu in this "
          f"process), {wall / evaluations:.3f} s per evaluation; best J "
          + ", ".join(f"{n} {t.J:.4f}" for n, t in tuning.tuned.items()))


def bench_lti(out: Path) -> None:
    for label, how in (("-j 1", {}), ("-j 2", {"jobs": 2}),
                       ("--scheduler local:2", {"scheduler": "local:2"})):
        tuning, wall, cpu = timed(lambda: acstudy.tune(
            ROOT / "studies" / "lti-tune.toml", out=out / f"lti{len(how)}{label[-1]}", **how))
        report(f"lti-tune {label}", tuning, wall, cpu)


def bench_vcc(out: Path) -> None:
    data = tomllib.loads((ROOT / "studies" / "paper-global-tracking.toml").read_text())
    base = next(iter(data["scenarios"].values()))
    train = {k: v for k, v in base.items() if k not in ("references", "description")}
    train.update(duration=300.0, references={
        "pe": {"kind": "ramps", "points": [[0.0, 2.0e5], [100.0, 2.0e5], [130.0, 2.1e5]]},
        "SH": {"kind": "constant", "value": 8.0}}, initial={"pe": 2.0e5, "SH": 8.0})
    data["scenarios"]["pe-step-train"] = train
    data["run"] = dict(data.get("run", {}), scenarios=[s for s in data["scenarios"]
                                                       if s != "pe-step-train"])
    baseline = next(n for n, c in data["controllers"].items() if c.get("baseline"))
    data["controllers"] = {baseline: data["controllers"][baseline]}
    data["tune"] = {"scenarios": ["pe-step-train"], "budget": 10, "popsize": 2,
                    "constraints": [{"metric": "min_SH", "signal": "SH", "min": 2.0}],
                    "parameters": {baseline: {"loops.0.tau_c": [2.0, 40.0],
                                              "loops.1.tau_c": [2.0, 60.0]}}}
    path = out / "paper-global-tracking-tune.toml"  # the study names no files
    path.write_text(tomli_w.dumps(data))
    tuning, wall, cpu = timed(lambda: acstudy.tune(path, out=out / "vcc"))
    report("paper-global-tracking pid, 300 s step", tuning, wall, cpu)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vcc", action="store_true", help="also the PI on the A/C plant")
    parser.add_argument("--out", type=Path, help="results root (default: a temporary folder)")
    args = parser.parse_args()
    print_load()
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        bench_lti(out)
        if args.vcc:
            bench_vcc(out)
    print_load()


if __name__ == "__main__":
    main()
