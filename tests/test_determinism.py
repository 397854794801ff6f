"""Deterministic designs: the same declaration gives the same design with another BLAS thread
count or CPU kernel (OPENBLAS_CORETYPE emulates another machine), and the design digest says so.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import ortho_group
from test_report import section, tables
from test_traces import make_result_dir

from acstudy.lpv import reduce_system
from acstudy.report import build_report
from acstudy.lpv.hulls import sum_normalized, weighting_matrix
from acstudy_control.bank import bank_digest

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(ROOT / "plugins")])}

#: a 4-vertex polytopic H-inf design (3 states, nw = nz = 2, nu = ny = 1); prints gamma and
#: the digest of its controllers
SMALL_DESIGN = """
import json, numpy as np, control
from acstudy.synthesis import hinf_polytopic
from acstudy_control.bank import bank_digest
rng = np.random.default_rng(4)
A0 = rng.standard_normal((3, 3)) - 1.5 * np.eye(3)
B, C = rng.standard_normal((3, 3)), rng.standard_normal((3, 3))
D = np.array([[0, 0, 0], [0, 0, 1.0], [0, 1.0, 0]])
vertices = [control.ss(A0 + 0.4 * rng.standard_normal((3, 3)), B, C, D) for _ in range(4)]
result = hinf_polytopic(vertices, 1, 1)
print(json.dumps({"gamma": result.gamma, "digest": bank_digest(
    [(K.A, K.B, K.C, K.D) for K in result.controllers])}))
"""


def run_design(code: str, **env: str) -> dict:
    done = subprocess.run([sys.executable, "-c", code], env={**ENV, **env}, cwd=ROOT,
                          capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_small_design_is_the_same_on_other_thread_counts_and_kernels():
    runs = [run_design(SMALL_DESIGN, OPENBLAS_NUM_THREADS="1"),
            run_design(SMALL_DESIGN, OPENBLAS_NUM_THREADS="2"),
            run_design(SMALL_DESIGN, OPENBLAS_CORETYPE="Prescott")]
    for other in runs[1:]:
        assert other["gamma"] == pytest.approx(runs[0]["gamma"], rel=1e-6)
        assert other["digest"] == runs[0]["digest"]


def test_balanced_reduction_does_not_depend_on_the_state_units():
    # states in units 1e-6 .. 1e6 apart (as Pa next to void fractions): the Hankel singular
    # values are invariant under x = T x', so they must match the well-scaled system's
    rng = np.random.default_rng(0)
    n = 6
    A = rng.standard_normal((n, n)) - 4.0 * np.eye(n)
    B, C, D = rng.standard_normal((n, 3)), rng.standard_normal((2, n)), np.zeros((2, 3))
    T = np.diag(np.logspace(-6, 6, n))
    reference = reduce_system(A, B, C, D, 2, "truncation")
    scaled = reduce_system(np.linalg.solve(T, A @ T), np.linalg.solve(T, B), C @ T, D, 2,
                           "truncation")
    assert np.allclose(scaled.hankel, reference.hankel, rtol=1e-9, atol=0)
    # output coordinates: the reduced model is unique for the transfer function
    assert np.allclose(scaled.A, reference.A, rtol=1e-8, atol=1e-10 * abs(reference.A).max())
    assert np.allclose(scaled.B, reference.B, rtol=1e-8, atol=1e-10 * abs(reference.B).max())


@pytest.mark.parametrize("hull", ["snnn", "ino", "rno", "cno", "mvs"])
def test_hulls_depend_on_the_span_only(hull):
    # an SVD returns any orthonormal basis of the span (signs, rotations): the hull must not
    # depend on which
    axis = np.linspace(0.0, 1.0, 7)
    span = np.column_stack([np.ones_like(axis), np.sin(2 * axis), axis ** 2])
    Q = np.linalg.qr(span)[0]
    other = Q @ (ortho_group.rvs(3, random_state=1) * np.array([1.0, -1.0, 1.0]))
    assert np.allclose(sum_normalized(other), sum_normalized(Q), atol=1e-12)
    W, _ = weighting_matrix(Q, hull)
    W_other, _ = weighting_matrix(other, hull)
    assert np.allclose(W_other, W, atol=1e-9)
    assert np.allclose(W.sum(axis=1), 1.0) and W.min() >= -1e-12
    # the same column space: W = span G for some G
    G = np.linalg.lstsq(span, W, rcond=None)[0]
    assert np.allclose(span @ G, W, atol=1e-10)


def test_bank_digest_sees_the_design_not_its_state_basis():
    rng = np.random.default_rng(2)
    bank = [(rng.standard_normal((3, 3)) - 3 * np.eye(3), rng.standard_normal((3, 2)),
             rng.standard_normal((2, 3)), rng.standard_normal((2, 2))) for _ in range(4)]
    T = rng.standard_normal((3, 3)) + 3 * np.eye(3)
    Ti = np.linalg.inv(T)
    similar = [(Ti @ A @ T, Ti @ B, C @ T, D) for A, B, C, D in bank]
    assert bank_digest(similar) == bank_digest(bank)
    # one member's gain 1 % off is another design
    changed = [bank[0], bank[1], (bank[2][0], 1.01 * bank[2][1], bank[2][2], bank[2][3]),
               bank[3]]
    assert bank_digest(changed) != bank_digest(bank)
    # a different basis per member changes the blended controller between them
    mixed = [similar[0], bank[1], similar[2], bank[3]]
    assert bank_digest(mixed) != bank_digest(bank)


def test_design_table_prints_the_design_digest(tmp_path):
    result_dir = make_result_dir(tmp_path)
    manifest = json.loads((result_dir / "manifest.json").read_text())
    for run in manifest["runs"]:
        if run["controller"] == "hinf":
            run.update(design={"gamma": 2.5}, design_digest="0123456789ab")
        elif run["controller"] == "pid":
            run["design"] = {"gamma": 12.5}
    (result_dir / "manifest.json").write_text(json.dumps(manifest))
    report = build_report(result_dir).read_text()
    design = [t for t in tables(section(report, "step")) if t["header"][0] == "gamma"]
    assert design and design[0]["header"][-1] == "digest"
    assert design[0]["`hinf`"][-1] == "`0123456789ab`" and design[0]["`pid`"][-1] == "—"


#: designs one controller of a study with the given BLAS threads; prints its summary and digest
STUDY_DESIGN = """
import json, sys, tomllib
from pathlib import Path
from threadpoolctl import threadpool_limits
from acstudy.workspace import Workspace
study, name, threads, out = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
data = tomllib.loads(Path(study).read_text())
with threadpool_limits(limits=threads, user_api="blas"):
    ws = Workspace(data, Path(study), Path(out))
    context = ws.controller_context(name, next(iter(data["scenarios"])))
    component = ws.registry.get("controller", data["controllers"][name]["plugin"])
    controller = component.factory(ws.study.params[f"controllers.{name}"], context)
print(json.dumps({"summary": controller.design_summary(),
                  "digest": controller.design_digest()}))
"""


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["hinf-lpv", "hinf-tp", "switched-lpv"])
def test_paper_designs_are_the_same_with_one_and_two_blas_threads(controller, tmp_path):
    study = str(ROOT / "studies" / "paper-global-tracking.toml")
    runs = [run_design_study(study, controller, threads, tmp_path / f"threads-{threads}")
            for threads in (1, 2)]
    assert runs[1]["digest"] == runs[0]["digest"]
    assert runs[1]["summary"]["gamma"] == pytest.approx(runs[0]["summary"]["gamma"], rel=1e-6)


def run_design_study(study: str, controller: str, threads: int, out: Path) -> dict:
    done = subprocess.run([sys.executable, "-c", STUDY_DESIGN, study, controller, str(threads),
                           str(out)], env=ENV, cwd=ROOT, capture_output=True, text=True,
                          check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])
