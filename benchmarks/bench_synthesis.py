"""Timings of the LMI syntheses on a problem the size of the A/C design (printed, not asserted).

Design-model stand-in: a stiff stable 11-state plant (eigenvalues -0.12 ... -190 1/s), inputs
[Nc, alpha] through a first-order actuator filter (2 states), outputs [pe, SH], two integral-type
error weights 0.3/(s + 1e-3), 0.1/(s + 1e-3) (2 states): 15 states. w = [dm_ea, dm_ca, pe_r, SH_r,
n_pe, n_SH] (6), z = [We e_pe, We e_SH, Wu Nc, Wu alpha, Wy pe, Wy SH] (6), y = measured tracking
errors (2), u = actuator commands (2). Nine vertices perturb A and the plant input matrix (which
sits behind the actuator filter, so B2, C2, D12, D21 stay vertex-independent).

Run: python benchmarks/bench_synthesis.py [--region]   (--region adds the polytopic design with a
pole region, which solves the full change-of-variables LMIs and takes minutes)
"""

from __future__ import annotations

import os
import sys
import time

import control
import numpy as np

from acstudy.synthesis import hinf_lti, hinf_norm, hinf_polytopic, pole_region
from acstudy.synthesis.plant import Partition, closed_loop


def ac_sized_vertices(n_vertices: int = 9, seed: int = 0) -> list[control.StateSpace]:
    rng = np.random.default_rng(seed)
    n, nd = 11, 2
    eig = -np.geomspace(0.12, 190.0, n)
    V = np.eye(n) + 0.3 * rng.standard_normal((n, n))
    Bp = rng.standard_normal((n, 2))
    Bd = rng.standard_normal((n, nd))
    Cp = rng.standard_normal((2, n))
    vertices = []
    for _ in range(n_vertices):
        lam = eig * (1 + 0.3 * rng.uniform(-1, 1, n))
        Ap = V @ np.diag(lam) @ np.linalg.inv(V)
        Bv = Bp * (1 + 0.5 * rng.uniform(-1, 1, (n, 2)))
        vertices.append(_augment(Ap, Bv, Bd, Cp))
    return vertices


def _augment(Ap, Bp, Bd, Cp) -> control.StateSpace:
    """States [x (11), actuator (2), error weights (2)]; inputs [w (6), u (2)]; outputs
    [z (6), y (2)]."""
    n = Ap.shape[0]
    wa, eps = 20.0, 1e-3
    ke, wu, noise = np.array([0.3, 0.1]), 2.0, np.array([0.5, 0.2])
    A = np.zeros((n + 4, n + 4))
    A[:n, :n], A[:n, n:n + 2] = Ap, Bp
    A[n:n + 2, n:n + 2] = -wa * np.eye(2)
    A[n + 2:, :n], A[n + 2:, n + 2:] = -Cp, -eps * np.eye(2)     # weight states integrate r - y
    B1 = np.zeros((n + 4, 6))
    B1[:n, :2] = Bd
    B1[n + 2:, 2:4] = np.eye(2)
    B2 = np.zeros((n + 4, 2))
    B2[n:n + 2] = wa * np.eye(2)
    C1 = np.zeros((6, n + 4))
    C1[0:2, n + 2:] = np.diag(ke)
    C1[4:6, :n] = 0.1 * Cp
    D12 = np.zeros((6, 2))
    D12[2:4] = wu * np.eye(2)
    C2 = np.hstack([-Cp, np.zeros((2, 2)), np.zeros((2, 2))])
    D21 = np.hstack([np.zeros((2, 2)), np.eye(2), np.diag(noise)])
    return control.StateSpace(A, np.hstack([B1, B2]), np.vstack([C1, C2]),
                              np.block([[np.zeros((6, 6)), D12], [D21, np.zeros((2, 2))]]))


def _timed(label: str, run):
    t, cpu = time.perf_counter(), time.process_time()
    result = run()
    print(f"{label:<42s}{time.perf_counter() - t:7.2f} s (cpu {time.process_time() - cpu:6.2f} s)  "
          f"gamma_opt {result.gamma_opt:.5g}, "
          f"certified {result.gamma:.5g}, " + (
              f"achieved {result.achieved:.5g}" if hasattr(result, "achieved")
              else f"worst verified {result.verification.worst_norm:.5g} "
                   f"({'passed' if result.verification.passed else 'FAILED'})"))
    return result


def _norm_timings(P: control.StateSpace, K: control.StateSpace, repeats: int = 20) -> None:
    """acstudy.synthesis.hinf_norm against python-control's SLICOT norm on one closed loop."""
    cl = closed_loop(Partition.from_statespace(P, 2, 2), K)
    for label, norm in (("hinf_norm (acstudy)", hinf_norm),
                        ("control.norm (SLICOT AB13DD)",
                         lambda sys: float(control.norm(sys, "inf", tol=1e-9)))):
        t = time.perf_counter()
        for _ in range(repeats):
            value = norm(cl)
        print(f"{label + f' ({cl.nstates}-state closed loop)':<42s}"
              f"{(time.perf_counter() - t) / repeats * 1e3:7.2f} ms per call, norm {value:.10g}")


def main() -> None:
    vertices = ac_sized_vertices()
    print(f"plant: {vertices[0].nstates} states, 6 w, 6 z, 2 y, 2 u; {len(vertices)} vertices; "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    region = pole_region(rmax=500.0)
    lti = _timed("hinf_lti (vertex 0)", lambda: hinf_lti(vertices[0], 2, 2))
    _norm_timings(vertices[0], lti.controller)
    _timed("hinf_lti (vertex 0, Re(s) > -500)",
           lambda: hinf_lti(vertices[0], 2, 2, pole_region=region))
    _timed("hinf_polytopic (9 vertices, 20 checks)", lambda: hinf_polytopic(vertices, 2, 2))
    if "--region" in sys.argv:   # full change-of-variables LMIs at 9 vertices: minutes
        _timed("hinf_polytopic (9 vertices, Re(s) > -500)",
               lambda: hinf_polytopic(vertices, 2, 2, pole_region=region))


if __name__ == "__main__":
    main()
