"""acstudy.blas: inside ``one_blas_thread`` every BLAS runs on one thread, a BLAS loaded inside
the block included (scipy's OpenBLAS is not numpy's and loads at the first scipy.linalg import),
and so do the worker processes a study starts."""

import subprocess
import sys

import pytest

PROBE = """
import numpy, json
from threadpoolctl import threadpool_info
from acstudy.blas import one_blas_thread
before = {i["filepath"] for i in threadpool_info() if i["user_api"] == "blas"}
with one_blas_thread():
    import scipy.linalg
    scipy.linalg.expm(numpy.eye(3))
    inside = [(i["filepath"], i["num_threads"]) for i in threadpool_info()
              if i["user_api"] == "blas"]
print(json.dumps({"before": sorted(before), "inside": inside}))
"""


def test_a_blas_loaded_inside_the_block_runs_on_one_thread():
    import json
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True,
                         check=True, env={"PATH": "", "OPENBLAS_NUM_THREADS": "2"})
    seen = json.loads(out.stdout)
    loaded_inside = [p for p, _ in seen["inside"] if p not in seen["before"]]
    if not loaded_inside:
        pytest.skip("scipy shares numpy's BLAS here: nothing is loaded inside the block")
    assert all(threads == 1 for _, threads in seen["inside"]), seen["inside"]


def test_the_environment_is_restored(monkeypatch):
    import os
    from acstudy.blas import ENVIRONMENT, one_blas_thread
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    with one_blas_thread():
        assert all(os.environ[name] == "1" for name in ENVIRONMENT)
    assert os.environ["OMP_NUM_THREADS"] == "3" and "OPENBLAS_NUM_THREADS" not in os.environ
