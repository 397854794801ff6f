"""Cost of a study's variants (printed, not asserted): studies/robustness-demo.toml's 22 variants
of vcc-mbm (2 declared, 20 sampled) against one compiled plant library.

1. The nominal plant and its compiled simulator, from a cold compiled-code cache (the property
   tables are copied into a fresh ACSTUDY_CACHE_DIR, so only the C build is cold; --warm keeps
   the user's cache).
2. Each variant as the runner builds it: ``with_parameters`` on the nominal plant, the trim of
   its initial point on global tracking, its simulator and 10 samples; the number of compiled
   libraries before and after (one build serves every variant).

    python benchmarks/bench_variants.py [--warm]
"""

import os
import shutil
import sys
import tempfile
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STUDY = ROOT / "studies" / "robustness-demo.toml"


def cold_cache() -> None:
    """Point ACSTUDY_CACHE_DIR at a new directory holding the user's cache but its C code."""
    cold = Path(tempfile.mkdtemp(prefix="acstudy-cold-"))
    home = Path.home() / ".cache" / "acstudy"
    for entry in home.iterdir() if home.is_dir() else ():
        if entry.name != "compiled":
            (shutil.copytree if entry.is_dir() else shutil.copy2)(entry, cold / entry.name)
    os.environ["ACSTUDY_CACHE_DIR"] = str(cold)


def main(warm: bool) -> None:
    if not warm:
        cold_cache()
    from acstudy.paths import user_cache_dir
    from acstudy.workspace import Workspace

    def libraries() -> int:
        return len(list((user_cache_dir() / "compiled").glob("*.so")))

    with tempfile.TemporaryDirectory() as out:
        ws = Workspace(tomllib.loads(STUDY.read_text()), STUDY, Path(out))
        start = time.perf_counter()
        plant = ws.plant
        built = time.perf_counter()
        plant.simulator(0.1)
        compiled = time.perf_counter()
        before = libraries()
        print(f"nominal plant {built - start:.2f} s, its simulator "
              f"({'warm' if warm else 'cold'} cache) {compiled - built:.2f} s; "
              f"compiled libraries {before}")
        names = [v for v in ws.variants if v != "nominal"]
        costs = []
        for name in names:
            tick = time.perf_counter()
            variant = ws.variant_plant(name)
            point = ws.initial_point("global-tracking", name)
            simulator = variant.simulator(0.1)
            simulator.reset(point)
            for _ in range(10):
                simulator.advance(point.inputs, point.disturbances)
            costs.append(time.perf_counter() - tick)
        print(f"{len(names)} variants (with_parameters + trim + simulator + 10 samples): "
              f"{sum(costs):.2f} s in all, {1e3 * sum(costs) / len(costs):.0f} ms mean, "
              f"{1e3 * max(costs):.0f} ms max; compiled libraries {libraries()} "
              f"({libraries() - before} built for the variants)")


if __name__ == "__main__":
    main("--warm" in sys.argv[1:])
