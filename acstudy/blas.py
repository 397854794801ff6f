"""One BLAS thread for everything a study computes.

A product's sums are split differently on two threads than on one, so a design or a run's last
digits would depend on the thread count (and a 900 s closed loop turns 1e-16 into 1e-11). Every
matrix acstudy multiplies is small, so threads buy nothing: a study runs with one BLAS thread
per process and gets its parallelism from processes (``-j``, Dask workers).

``threadpoolctl`` limits only the libraries already loaded; a BLAS loaded later (scipy's own
OpenBLAS, loaded at the first ``scipy.linalg`` import, is not numpy's) would start with one
thread per core. The environment variables the BLAS libraries read when they load are set as
well, so libraries loaded inside the block, and worker processes started inside it, get one
thread too (as Dask's nanny does for its workers).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager

from threadpoolctl import threadpool_limits

#: what OpenBLAS, MKL, BLIS and OpenMP read when they load (each set to 1)
ENVIRONMENT = ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS", "OMP_NUM_THREADS")


@contextmanager
def one_blas_thread() -> Iterator[None]:
    """Inside: every BLAS loaded (or loaded later, here or in a child process) on one thread;
    the environment is restored on exit (libraries loaded inside keep their one thread)."""
    saved = {name: os.environ.get(name) for name in ENVIRONMENT}
    os.environ.update(dict.fromkeys(ENVIRONMENT, "1"))
    try:
        with threadpool_limits(limits=1):
            yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
