"""Timings of the TP model transformation (printed, not asserted).

A smooth synthetic grid LPV model: 11 states, 2 inputs, 3 outputs on a 30 x 5 grid over
(pe, SH) = [180, 220] kPa x [2, 15] K, with each hull type; ranks [3, 3] (the paper's choice), with and
without keep_ranks, and ranks from tol = 1e-10.

    python benchmarks/bench_lpv.py
"""

import time
import warnings

import numpy as np

from acstudy.lpv import HULLS, GridLPV, tp_transform


REPEATS = 5
"""Each timing is the best of this many runs."""


def synthetic_model() -> GridLPV:
    rng = np.random.default_rng(0)
    n, m, q = 11, 2, 3
    pe, sh = np.linspace(180e3, 220e3, 30), np.linspace(2.0, 15.0, 5)
    x, y = np.meshgrid((pe - 180e3) / 40e3, (sh - 2.0) / 13.0, indexing="ij")
    terms = [np.ones_like(x), x, np.exp(-2 * x) * (1 + y), np.sin(3 * x) * y ** 2,
             1 / (1 + x + y)]
    stable = -np.diag(np.geomspace(0.12, 300.0, n))
    A = stable + sum(np.multiply.outer(t, 0.1 * rng.normal(size=(n, n))) for t in terms[1:])
    B = sum(np.multiply.outer(t, rng.normal(size=(n, m))) for t in terms)
    C = sum(np.multiply.outer(t, rng.normal(size=(q, n))) for t in terms[:3])
    return GridLPV({"pe": pe, "SH": sh}, A, B, C, np.zeros(x.shape + (q, m)))


def main() -> None:
    grid = synthetic_model()
    print(f"{grid}; tensor {grid.system_tensor.shape}")
    configurations = (([3, 3], True, "ranks [3, 3], keep_ranks"),
                      ([3, 3], False, "ranks [3, 3], constant function appended if missing"),
                      (None, False, "ranks from tol 1e-10"))
    for ranks, keep_ranks, label in configurations:
        print(f"\n{label}")
        print(f"{'hull':6s} {'best ms':>9s} {'ranks':>9s} {'vertices':>8s} {'max rel err':>12s}")
        for hull in HULLS:
            times = []
            for _ in range(REPEATS):
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    start = time.perf_counter()
                    tp = tp_transform(grid, ranks, hull=hull, keep_ranks=keep_ranks)
                    times.append(time.perf_counter() - start)
            elapsed = min(times)
            error = tp.error(n_random=100).relative()["random_max"]
            print(f"{hull:6s} {1e3 * elapsed:9.1f} {str(tp.ranks):>9s} {tp.n_vertices:8d} "
                  f"{error:12.2e}")


if __name__ == "__main__":
    main()
