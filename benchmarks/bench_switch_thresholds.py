"""Sensitivity of "vcc-switched" to its mode thresholds (printed, not asserted).
Run: python benchmarks/bench_switch_thresholds.py [variant ...]

The scenario is ``studies/startup-shutdown.toml`` shortened: soaked at 30 C (both air inlets),
the clutch engages at 0 s (1500 rpm, valve 45 %), releases at 120 s, engages again at 300 s; 420
s at 0.1 s samples. Each variant scales one threshold by 2 or 0.5 (the hysteresis lengths
``ZETA_OFF``/``ZETA_ON`` 0.01/0.03 together, the superheated zone's ``DESUPERHEAT_ON`` 300 W, the
``DWELL`` 0.2 s and its ``DWELL_RELEASE`` 0.1, the flooded inlet's ``INLET_SHARE`` 0.003) in its
own process. The guards are compiled into the mode libraries, so the
variants that scale a guard's threshold run uncompiled (CasADi's virtual machine: the same
values, a few minutes each) rather than compile ten libraries each. Outcomes:

- the switch times: the evaporator's first flooding after the release and its recovery after
  each engagement, the condenser's subcooled zone back after each engagement (s after the
  clutch switch);
- the SH minimum over the 60 s after each engagement (K; 0 while flooded) and after the first
  second of them (the flooded start itself is the same in every variant);
- the charge location at the end of the stop: the evaporator's share of the charge, -;

and each outcome's relative change against the nominal thresholds, flagged (*) above 10 %.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

VARIANTS = {
    "nominal": {},
    "zeta x2": {"ZETA_OFF": 2.0, "ZETA_ON": 2.0},
    "zeta x0.5": {"ZETA_OFF": 0.5, "ZETA_ON": 0.5},
    "desuperheat x2": {"DESUPERHEAT_ON": 2.0},
    "desuperheat x0.5": {"DESUPERHEAT_ON": 0.5},
    "dwell x2": {"DWELL": 2.0},
    "dwell x0.5": {"DWELL": 0.5},
    "dwell release x2": {"DWELL_RELEASE": 2.0},
    "dwell release x0.5": {"DWELL_RELEASE": 0.5},
    "inlet share x2": {"INLET_SHARE": 2.0},
    "inlet share x0.5": {"INLET_SHARE": 0.5},
}
ON, OFF, AGAIN, END = 0.0, 120.0, 300.0, 420.0
FLAG = 0.10


def _scaled(factors: dict[str, float]) -> None:
    """Scale the thresholds in every module that holds them (before any plant is built)."""
    from acstudy_vcc import switched_condenser, switched_evaporator, switched_simulator
    for name, factor in factors.items():
        for module in (switched_evaporator, switched_condenser, switched_simulator):
            if hasattr(module, name):
                setattr(module, name, getattr(module, name) * factor)


def outcomes(factors: dict[str, float]) -> dict[str, float]:
    """The outcomes (module docstring) of one variant, in this process."""
    _scaled(factors)
    from acstudy_vcc.switched_modes import split
    from acstudy_vcc.switched_parameters import SwitchedParams
    from acstudy_vcc.switched_plant import make_switched
    # the other thresholds are in the compiled guards and rates
    compiled = set(factors) <= {"DWELL", "DWELL_RELEASE"}
    plant = make_switched(SwitchedParams(simulation={"compile": compiled}))
    soak = plant.trim({"Nc": 0.0, "alpha": 45.0}, {"T_ea_in": 303.15, "T_ca_in": 303.15})
    sim = plant.simulator(0.1)
    sim.reset(soak)
    sh, share = [], np.nan
    for k in range(int(END / 0.1)):
        t = k * 0.1
        u = np.array([0.0 if OFF <= t < AGAIN else 1500.0, 45.0])
        sim.advance(u, soak.disturbances)
        sh.append(sim.outputs(u, soak.disturbances)[3])
        if abs(sim.time - AGAIN) < 1e-6:
            masses = np.asarray(plant.models[sim.mode].storage(sim.state), float).ravel()
            share = masses[0] / masses.sum()
    sh, times = np.array(sh), 0.1 * np.arange(1, len(sh) + 1)

    def first(after, test):
        return next((t - after for t, a, b in sim.events if t >= after and "/" in a
                     and test(split(a), split(b))), np.nan)
    floods = first(OFF, lambda a, b: a[0] == "superheated" and b[0] == "flooded")
    result = {"flood after release": floods, "stop: evaporator share": share}
    for label, t0 in (("start", ON), ("restart", AGAIN)):
        result[f"{label}: evaporator recovers"] = first(
            t0, lambda a, b: a[0] == "flooded" and b[0] == "superheated")
        result[f"{label}: subcooled zone back"] = first(
            t0, lambda a, b: a[1] != "subcooled" and b[1] == "subcooled")
        window = (times > t0 + 1.0) & (times <= t0 + 60.0)
        result[f"{label}: min SH after 1 s"] = float(sh[window].min())
    return result


def main(names: list[str]) -> None:
    rows = {}
    for name in names or list(VARIANTS):
        done = subprocess.run([sys.executable, __file__, "--variant", name],
                              capture_output=True, text=True)
        if done.returncode != 0:
            print(f"{name}: failed\n{done.stderr[-2000:]}")
            continue
        rows[name] = json.loads(done.stdout.strip().splitlines()[-1])
        print(f"{name}: done", flush=True)
    nominal = rows.get("nominal")
    keys = list(next(iter(rows.values())))
    print(f"\n{'outcome':32s}" + "".join(f"{n:>18s}" for n in rows))
    for key in keys:
        cells = []
        for name, row in rows.items():
            value = row[key]
            cell = f"{value:.4g}"
            if nominal is not None and name != "nominal" and np.isfinite(value) and \
                    np.isfinite(nominal[key]) and nominal[key] != 0:
                change = (value - nominal[key]) / abs(nominal[key])
                cell += f" ({change:+.0%}){'*' if abs(change) > FLAG else ''}"
            cells.append(cell)
        print(f"{key:32s}" + "".join(f"{c:>18s}" for c in cells))
    print(f"\n* : more than {FLAG:.0%} from the nominal thresholds' outcome")


if __name__ == "__main__":
    if sys.argv[1:2] == ["--variant"]:
        from threadpoolctl import threadpool_limits
        with threadpool_limits(1):
            print(json.dumps(outcomes(VARIANTS[sys.argv[2]])))
    else:
        main(sys.argv[1:])
