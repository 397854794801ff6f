"""The studies of "vcc-switched" end to end (slow: minutes, first run builds the mode
libraries): startup-shutdown, sc03-clutch-cycling, condenser-zones and evaporator-flooding run
to the end, every clutch and zone switch with the charge kept to 1e-9, the stop equalizing at
Psat(30 C) from CoolProp."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from CoolProp.CoolProp import PropsSI

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
SUBCOOLED, SATURATED_INLET, TWO_PHASE, VAPOUR = 1, 3, 4, 5  # condenser_mode values
TWO_PHASE_OUTLET = 2


def run_study(name, tmp_path):
    """Run studies/NAME.toml into ``tmp_path``; the trace of its nominal run."""
    return run_variants(name, tmp_path)["nominal"]


def run_variants(name, tmp_path):
    """Run studies/NAME.toml into ``tmp_path``; the trace of each variant's run (one run per
    variant), by variant."""
    done = subprocess.run([sys.executable, "-m", "acstudy.cli", "run",
                           str(ROOT / "studies" / f"{name}.toml"), "-o", str(tmp_path)],
                          capture_output=True, text=True, timeout=1800)
    assert done.returncode == 0, done.stdout + done.stderr
    manifest = json.loads((tmp_path / name / "manifest.json").read_text())
    assert {r["status"] for r in manifest["runs"]} == {"ok"}
    assert len({r["variant"] for r in manifest["runs"]}) == len(manifest["runs"])
    return {r["variant"]: pd.read_parquet(tmp_path / name / r["trace"])
            for r in manifest["runs"]}


@pytest.fixture(scope="module")
def startup_shutdown(tmp_path_factory):
    """studies/startup-shutdown.toml run once: its directory and the trace of each valve
    behaviour (nominal: held; valve-closed)."""
    out = tmp_path_factory.mktemp("startup-shutdown")
    return out / "startup-shutdown", run_variants("startup-shutdown", out)


def transitions(trace, column):
    values = trace[f"internal/plant.{column}"].to_numpy()
    return {(int(a), int(b)) for a, b in zip(values[:-1], values[1:]) if a != b}


def charge_drift(trace):
    charge = trace["output/charge"].to_numpy()
    return np.abs(charge / charge[0] - 1).max()


def first_law(trace):
    """The run's first-law residual relative to the energy that flowed through the cycle, at
    its end and the largest on the way."""
    residual = trace["internal/plant.first_law_residual"].to_numpy()
    throughput = trace["internal/plant.energy_throughput"].to_numpy()[-1]
    return abs(residual[-1]) / throughput, np.abs(residual).max() / throughput


def test_startup_shutdown(startup_shutdown):
    trace = startup_shutdown[1]["nominal"]
    assert trace["time"].iloc[-1] == 1000.0
    assert charge_drift(trace) < 1e-9
    psat = PropsSI("P", "T", 303.15, "Q", 0, "R134a")
    before_restart = trace.loc[trace["time"].sub(699.9).abs().idxmin()]
    assert before_restart["output/pe"] == pytest.approx(psat, rel=1e-4)
    assert before_restart["output/pc"] == pytest.approx(psat, rel=1e-4)
    assert transitions(trace, "evaporator_mode") == {(1, 2), (2, 1)}
    assert {(SUBCOOLED, SATURATED_INLET), (SATURATED_INLET, TWO_PHASE), (TWO_PHASE, VAPOUR),
            (VAPOUR, TWO_PHASE), (TWO_PHASE, TWO_PHASE_OUTLET),
            (TWO_PHASE_OUTLET, SUBCOOLED)} <= transitions(trace, "condenser_mode")
    # the two starts (from the equalized soak and from the drained condenser) end at the same
    # running equilibrium
    for name in ("output/pe", "output/pc", "output/SH"):
        at = (trace.loc[trace["time"].sub(t).abs().idxmin(), name] for t in (299.9, 999.9))
        assert next(at) == pytest.approx(next(at), rel=1e-6)
    # the first law within 1e-6 of the energy that flowed (the simulator's error control)
    end, worst = first_law(trace)
    assert end < 1e-6 and worst < 1e-6


def test_startup_shutdown_with_the_valve_closed_at_the_stop(startup_shutdown):
    """Variant valve-closed (valve_at_stop = "close"): no valve flow while stopped, so the
    pressures do not equalize through it; the condenser keeps its liquid (a subcooled zone) and
    the evaporator dries to a superheated outlet; the restart reaches the same running
    equilibrium as the first start."""
    trace = startup_shutdown[1]["valve-closed"]
    assert trace["time"].iloc[-1] == 1000.0 and charge_drift(trace) < 1e-9
    time = trace["time"].to_numpy()
    stopped = (time > 300.05) & (time < 700.0)
    assert np.all(trace["internal/plant.alpha_valve"].to_numpy()[stopped] == 0.0)
    assert np.all(trace["output/m_valve"].to_numpy()[stopped] == 0.0)
    before_restart = trace.loc[trace["time"].sub(699.9).abs().idxmin()]
    psat = PropsSI("P", "T", 303.15, "Q", 0, "R134a")
    assert before_restart["output/pc"] == pytest.approx(psat, rel=1e-3)
    assert before_restart["output/pc"] - before_restart["output/pe"] > 0.1e5
    assert before_restart["internal/plant.condenser_mode"] == SATURATED_INLET
    assert before_restart["internal/plant.evaporator_mode"] == 1
    for name in ("output/pe", "output/pc", "output/SH"):
        at = (trace.loc[trace["time"].sub(t).abs().idxmin(), name] for t in (299.9, 999.9))
        assert next(at) == pytest.approx(next(at), rel=1e-6)
    end, worst = first_law(trace)
    assert end < 1e-6 and worst < 1e-6


def test_the_report_compares_the_two_valve_behaviours(startup_shutdown):
    """The stop metric per variant, against the traces: held, pc - pe falls within 0.1 bar
    in about 15 s; closed, never before the restart (more than 0.1 bar left)."""
    directory, traces = startup_shutdown
    metrics = pd.read_parquet(directory / "metrics.parquet").set_index(["variant", "metric"])
    for variant, trace in traces.items():
        time, diff = trace["time"].to_numpy(), (trace["output/pc"] - trace["output/pe"]).to_numpy()
        stopped = (time >= 300.0 - 1e-9) & (time < 700.0 - 1e-9)
        inside = np.flatnonzero(diff[stopped] <= 1e4)
        expected = 0.1 * inside[0] if len(inside) else np.inf
        assert metrics.loc[(variant, "equalize_time"), "value"] == pytest.approx(expected)
        assert metrics.loc[(variant, "restart_difference"), "value"] == pytest.approx(
            diff[stopped][-1])
    assert 5.0 < metrics.loc[("nominal", "equalize_time"), "value"] < 60.0
    assert metrics.loc[("valve-closed", "equalize_time"), "value"] == np.inf
    report = (directory / "report.md").read_text()
    assert "Every metric of `clutch` per variant" in report
    assert "`valve-closed` (plant_params.valve_at_stop close)" in report


def test_sc03_clutch_cycling(tmp_path):
    trace = run_study("sc03-clutch-cycling", tmp_path)
    assert trace["time"].iloc[-1] == 600.0
    assert charge_drift(trace) < 1e-9
    clutch = trace["internal/plant.clutch"].to_numpy()
    assert np.count_nonzero(np.diff(clutch)) >= 20
    assert np.all(trace["output/m_comp"].to_numpy()[clutch == 0.0] == 0.0)
    assert transitions(trace, "evaporator_mode") == {(1, 2), (2, 1)}
    # engaged, the air outlet stays above the release threshold, released below the engage
    # threshold (each switch located where the temperature crosses: the thermostat band
    # holds at every sample, to the lag of the wall)
    T = trace["internal/plant.T_ea_out"].to_numpy()
    assert T[clutch == 1.0].min() > 274.15 - 0.05 and T[clutch == 0.0].max() < 281.15 + 0.05
    end, worst = first_law(trace)
    assert end < 1e-6 and worst < 1e-6


def test_condenser_zones(tmp_path):
    """Low charge, compressor running: the subcooled zone vanishes with the superheated zone
    present (hot condenser air) and returns (cooler air); with a wide-open valve the
    superheated one vanishes too with the subcooled one absent (wet compression), and returns
    when the valve closes (the evaporator recovering too); the charge kept to 1e-9 in both
    runs, and wherever the condenser has a superheated zone the discharge is superheated."""
    done = subprocess.run([sys.executable, "-m", "acstudy.cli", "run",
                           str(ROOT / "studies" / "condenser-zones.toml"), "-o", str(tmp_path)],
                          capture_output=True, text=True, timeout=1800)
    assert done.returncode == 0, done.stdout + done.stderr
    manifest = json.loads((tmp_path / "condenser-zones" / "manifest.json").read_text())
    runs = {r["scenario"]: r for r in manifest["runs"]}
    assert {r["status"] for r in runs.values()} == {"ok"}
    hot, flood = (pd.read_parquet(tmp_path / "condenser-zones" / runs[s]["trace"])
                  for s in ("hot-air", "hot-air-flood"))
    assert hot["time"].iloc[-1] == 200.0 and flood["time"].iloc[-1] == 200.0
    for trace in (hot, flood):
        assert charge_drift(trace) < 1e-9
        assert trace["output/m_comp"].min() > 0.0  # the compressor runs throughout
        mode = trace["internal/plant.condenser_mode"].to_numpy()
        superheated = (mode == SUBCOOLED) | (mode == TWO_PHASE_OUTLET)
        assert np.all((trace["output/T_dis"] - trace["output/Tsat_c"])[superheated] > -1e-6)
    assert transitions(hot, "condenser_mode") == {(SUBCOOLED, TWO_PHASE_OUTLET),
                                                  (TWO_PHASE_OUTLET, SUBCOOLED)}
    assert transitions(hot, "evaporator_mode") == set()
    assert {(SUBCOOLED, TWO_PHASE_OUTLET), (TWO_PHASE_OUTLET, TWO_PHASE),
            (TWO_PHASE, TWO_PHASE_OUTLET)} <= transitions(flood, "condenser_mode")
    assert transitions(flood, "evaporator_mode") == {(1, 2), (2, 1)}
    end = flood.iloc[-1]  # recovered: superheated suction, the discharge superheated
    assert end["internal/plant.evaporator_mode"] == 1 and end["output/SH"] > 1.0
    assert end["internal/plant.condenser_mode"] == TWO_PHASE_OUTLET


def test_evaporator_flooding(tmp_path):
    trace = run_study("evaporator-flooding", tmp_path)
    assert trace["time"].iloc[-1] == 400.0
    assert charge_drift(trace) < 1e-9
    assert transitions(trace, "evaporator_mode") == {(1, 2), (2, 1)}
    condenser = transitions(trace, "condenser_mode")
    assert {(SUBCOOLED, SATURATED_INLET), (SATURATED_INLET, TWO_PHASE)} <= condenser
    flooded = trace["internal/plant.evaporator_mode"].to_numpy() == 2
    quality = trace["internal/plant.x_eo"].to_numpy()
    assert quality[flooded].min() < 0.8  # a wet suction
    wet = flooded & (quality < 1.0)  # (just after the switch the lumped fringe is superheated)
    assert np.abs(trace["output/SH"].to_numpy()[wet]).max() < 1e-9
    end = trace.iloc[-1]  # recovered: every zone back, superheated again
    assert end["internal/plant.condenser_mode"] == SUBCOOLED and end["output/SH"] > 1.0
    end, worst = first_law(trace)
    assert end < 1e-6 and worst < 1e-6
