"""The paper's closed-loop studies on the moving-boundary plant (slow: a few minutes each).

Acceptance figures, read from the recorded traces, for the four H-inf designs (gridded with a
constant or a parameter-dependent Lyapunov matrix, the paper's TP route on the reduced model, and
switched LPV over the whole box): in paper-global-tracking they keep pe within 2 kPa of its reference on every plateau after
settling (30 s after the ramp ends) and SH within 3 K of its reference after the first 20 s and
never below 1 K; in paper-disturbance SH never goes below 1 K, and the TP route (hinf-tp) also
keeps the tracking figures. The report puts hinf-lpv beside
the pid baseline with relative indices, and draws switched-lpv's switching sequence on its
partition. The sliding-mode controller smc meets the same tracking
figures in both studies, with an overall index J below the PID's and at most 1.5 times its
input variation (IAVU) on each input.
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
PLATEAUS = [(0.0, 300.0), (360.0, 600.0), (660.0, 900.0)]  # pe reference plateaus, s
SETTLE = 30.0  # s after a plateau starts


def run_study(name, tmp_path, timeout=900):
    done = subprocess.run([sys.executable, "-m", "acstudy.cli", "run",
                           str(ROOT / "studies" / f"{name}.toml"), "-o", str(tmp_path)],
                          capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, done.stdout + done.stderr
    out = tmp_path / name
    manifest = json.loads((out / "manifest.json").read_text())
    assert {r["status"] for r in manifest["runs"]} == {"ok"}
    traces = {r["controller"]: pd.read_parquet(out / r["trace"]) for r in manifest["runs"]}
    return out, traces


HINF = ("hinf-lpv", "hinf-lpv-rate", "hinf-tp", "switched-lpv")
STUDY_TIMEOUT = 2400  # s: the switched-lpv design alone takes about 9 min on a loaded machine


@pytest.fixture(scope="module")
def global_tracking(tmp_path_factory):
    return run_study("paper-global-tracking", tmp_path_factory.mktemp("results"),
                     timeout=STUDY_TIMEOUT)


@pytest.mark.parametrize("controller", HINF)
def test_global_tracking(global_tracking, controller):
    out, traces = global_tracking
    trace = traces[controller]
    t = trace["time"].to_numpy()
    pe_error = np.abs(trace["output/pe"] - trace["reference/pe"]).to_numpy()
    for start, end in PLATEAUS:
        settled = (t >= start + SETTLE) & (t <= end)
        assert pe_error[settled].max() < 2e3, (start, pe_error[settled].max())
    sh = trace["output/SH"].to_numpy()
    sh_error = np.abs(sh - trace["reference/SH"].to_numpy())
    assert sh_error[t >= 20.0].max() < 3.0
    assert sh.min() > 1.0
    report = (out / "report.md").read_text()
    assert controller in report and "pid" in report and "### Controller designs" in report
    metrics = pd.read_parquet(out / "metrics.parquet")
    iae = metrics[(metrics.metric == "IAE") & (metrics.controller == controller)]
    assert np.isfinite(iae["relative"]).all() and len(iae) == 2


def test_global_tracking_report_draws_the_switched_partition(global_tracking):
    out, traces = global_tracking
    assert set(traces["switched-lpv"]["internal/mode"].unique()) <= {1.0, 2.0}
    report = (out / "report.md").read_text()
    assert "figures/global-tracking-partition-switched-lpv.png" in report
    assert (out / "figures" / "global-tracking-partition-switched-lpv.png").stat().st_size > 0


@pytest.fixture(scope="module")
def disturbance(tmp_path_factory):
    return run_study("paper-disturbance", tmp_path_factory.mktemp("results"),
                     timeout=STUDY_TIMEOUT)


def test_disturbance_keeps_superheat(disturbance):
    _, traces = disturbance
    for controller in HINF:
        assert traces[controller]["output/SH"].min() > 1.0, controller


def assert_tracks(trace):
    t = trace["time"].to_numpy()
    pe_error = np.abs(trace["output/pe"] - trace["reference/pe"]).to_numpy()
    for start, end in PLATEAUS:
        settled = (t >= start + SETTLE) & (t <= end)
        assert pe_error[settled].max() < 2e3, (start, pe_error[settled].max())
    sh = trace["output/SH"].to_numpy()
    assert np.abs(sh - trace["reference/SH"].to_numpy())[t >= 20.0].max() < 3.0
    assert sh.min() > 1.0


def test_paper_route_tracks_through_the_disturbance(disturbance):
    """The reduced-model TP design keeps the tracking figures under the air-flow pulse too."""
    _, traces = disturbance
    assert_tracks(traces["hinf-tp"])


@pytest.mark.parametrize("study", ["global_tracking", "disturbance"])
def test_sliding_mode(study, request):
    out, traces = request.getfixturevalue(study)
    assert_tracks(traces["smc"])
    metrics = pd.read_parquet(out / "metrics.parquet")
    smc = metrics[metrics.controller == "smc"]
    assert smc[smc.metric == "J"]["value"].item() < 1.0
    iavu = smc[smc.metric == "IAVU"].set_index("signal")["relative"]
    assert set(iavu.index) == {"Nc", "alpha"} and (iavu <= 1.5).all(), iavu.to_dict()


# paper-full-envelope: segments with both references constant (SH steps at 100, 500, 900 s; pe
# ramps over 300-360 and 700-760 s); their last 60 s count as settled
ENVELOPE_SEGMENTS = [(0.0, 100.0), (100.0, 300.0), (360.0, 500.0), (500.0, 700.0),
                     (760.0, 900.0), (900.0, 1200.0)]


@pytest.fixture(scope="module")
def full_envelope(tmp_path_factory):
    return run_study("paper-full-envelope", tmp_path_factory.mktemp("results"), timeout=3600)


@pytest.mark.parametrize("controller", ["switched-lpv-2", "switched-lpv-3"])
def test_full_envelope_switched_lpv(full_envelope, controller):
    # switches both ways, SH above 1 K, settled within 2 kPa / 1 K of every plateau, and an
    # overall index J (against the PID) below that of hinf-lpv designed on the whole box
    out, traces = full_envelope
    trace = traces[controller]
    switch = trace["internal/switch"].to_numpy()
    assert (switch > 0).any() and (switch < 0).any()
    assert trace["output/SH"].min() > 1.0
    t = trace["time"].to_numpy()
    for start, end in ENVELOPE_SEGMENTS:
        settled = (t >= end - 60.0) & (t < end)
        for name, tol in (("pe", 2e3), ("SH", 1.0)):
            error = np.abs(trace[f"output/{name}"] - trace[f"reference/{name}"]).to_numpy()
            assert error[settled].max() < tol, (name, start, error[settled].max())
    metrics = pd.read_parquet(out / "metrics.parquet")
    J = metrics[metrics.metric == "J"].set_index("controller")["value"]
    assert J[controller] < J["hinf-lpv-box"], J.to_dict()


@pytest.mark.parametrize("controller", ["switched-lpv-2", "switched-lpv-3"])
def test_full_envelope_switched_gamma_is_a_fifth_of_the_whole_box(full_envelope, controller):
    # the certified gamma of each switched design at most 1/5 of the single whole-box design's
    # (same weights), read from the run records; the report tabulates both and the ratio
    out, _ = full_envelope
    manifest = json.loads((out / "manifest.json").read_text())
    gamma = {r["controller"]: r["design"]["gamma"] for r in manifest["runs"]
             if (r.get("design") or {}).get("gamma") is not None}
    assert gamma[controller] <= gamma["hinf-lpv-box"] / 5, gamma
    designs = (out / "report.md").read_text().split("### Controller designs")[1]
    header, _, *rows = designs.strip().split("\n\n")[0].splitlines()
    column = header.split(" | ").index("gamma / gamma of `hinf-lpv-box`")
    (row,) = [line for line in rows if line.startswith(f"| `{controller}`")]
    assert row.split(" | ")[column] == f"{gamma[controller] / gamma['hinf-lpv-box']:.3f}"
