"""Varying parameters of the vcc plants (``acstudy_vcc.varying``): runtime inputs of one
compiled library, so N variants cost one build and N trims. A variant against an independent
plant built with the changed value as a constant of its graph (trim and an open-loop trajectory),
the compiled code shared, the declaration and its bounds, and the physics of a few variants."""

import json
import math
import re

import numpy as np
import pytest

from acstudy import ParametricPlant, PlantError
from acstudy.cli import main
from acstudy_vcc import VccParams, make_descriptor, make_mbm, varying
from acstudy_vcc.cycle import DISTURBANCE_NAMES, build_cycle
from acstudy_vcc.plant import VccPlant, plant_signals
from acstudy_vcc.switched_modes import RUNNING
from acstudy_vcc.switched_parameters import SwitchedParams
from acstudy_vcc.switched_plant import make_switched, switched_signals

TARGETS = {"Nc": 1500.0, "SH": 5.0}
#: the reference plants evaluate their graph in CasADi's virtual machine: no build per
#: parameter set (the compiled code gives the same values bit for bit)
UNCOMPILED = {"simulation": {"compile": False}}


@pytest.fixture(scope="module")
def plant():
    return make_mbm()


@pytest.fixture(scope="module")
def point(plant):
    return plant.trim(TARGETS)


def open_loop(plant, start, samples=100, sample_time=0.1):
    """States and outputs after each of ``samples`` samples with a varying Nc and alpha."""
    sim = plant.simulator(sample_time)
    sim.reset(start)
    states, outputs = [], []
    for k in range(samples):
        u = start.inputs * np.array([1 + 0.05 * math.sin(0.21 * k),
                                     1 + 0.033 * math.cos(0.13 * k)])
        sim.advance(u, start.disturbances)
        states.append(sim.state)
        outputs.append(sim.outputs(u, start.disturbances))
    return np.array(states), np.array(outputs)


def relative(a, b):
    """Largest difference relative to each column's largest magnitude (absolute where the
    column is zero)."""
    scale = np.max(np.abs(b), axis=0)
    return float(np.max(np.abs(a - b) / np.where(scale > 0, scale, 1.0)))


# declaration ---------------------------------------------------------------------------------

def test_declared_parameters_are_flat_names_with_their_params_values():
    params = VccParams(system="automotive-r1234yf", condenser={"ua_air": 800.0})
    declared = plant_signals(params).parameters
    names = [p.name for p in declared]
    assert len(set(names)) == len(names) == len(varying.VARYING)
    assert all(re.fullmatch(r"[a-z][a-z0-9_]*", n) for n in names)  # TOML bare keys
    by_name = {p.name: p for p in declared}
    assert by_name["charge"].nominal == 0.125  # the named system's charge
    assert by_name["condenser_ua_air"].nominal == 800.0
    assert by_name["condenser_ua_air"].lower == 160.0
    assert by_name["condenser_ua_air"].upper == 4000.0
    assert by_name["compressor_isentropic_efficiency_factor"].nominal == 1.0
    assert by_name["valve_discharge_coefficient"].upper == 1.0  # a coefficient at most 1
    for p in declared:
        assert p.lower < p.nominal <= p.upper and p.unit and p.description
    assert not set(names) & set(DISTURBANCE_NAMES)  # the air side is the disturbances'
    # the signals hooks give the declaration without a plant (acstudy validate)
    assert switched_signals(SwitchedParams(system="automotive-r1234yf",
                                           condenser={"ua_air": 800.0})).parameters == declared


def test_a_variant_is_a_plant_with_the_same_declaration(plant):
    variant = plant.with_parameters({"evaporator_ua_air": 300.0})
    assert isinstance(plant, ParametricPlant) and isinstance(variant, ParametricPlant)
    assert variant.signals is plant.signals  # nominal values: the base plant's
    assert variant.params.evaporator.ua_air == 300.0
    assert variant.params.condenser == plant.params.condenser
    again = variant.with_parameters({"charge": 0.14})  # the others nominal, not the variant's
    assert again.params.evaporator.ua_air == 250.0 and again.params.charge == 0.14


def test_undeclared_and_out_of_bounds_values_are_refused(plant):
    with pytest.raises(PlantError, match="no varying parameter 'evaporator_ua'"):
        plant.with_parameters({"evaporator_ua": 300.0})
    with pytest.raises(PlantError, match=r"condenser_ua_air = 5000 W/K is outside its bounds "
                                         r"140-3500 W/K"):
        plant.with_parameters({"condenser_ua_air": 5000.0})
    with pytest.raises(PlantError, match="valve_discharge_coefficient = 1.1 - is outside its "
                                         "bounds 0.16-1 -"):
        plant.with_parameters({"valve_discharge_coefficient": 1.1})
    with pytest.raises(PlantError, match="charge = nan"):
        plant.with_parameters({"charge": math.nan})
    with pytest.raises(PlantError, match="constant parameters"):
        VccPlant(VccParams(**UNCOMPILED), parametric=False).with_parameters({"charge": 0.14})


# against the constant-parameter graph ----------------------------------------------------------

def test_the_constant_graph_is_the_same_function():
    cycle = build_cycle(VccParams())
    assert cycle.parameters == () and cycle.ode.size1_in(2) == len(DISTURBANCE_NAMES)
    parametric = build_cycle(VccParams(), varying.GRAPH)
    assert parametric.ode.size1_in(2) == len(DISTURBANCE_NAMES) + len(varying.GRAPH)
    assert "charge" not in varying.GRAPH  # the trim's, not the equations'
    with pytest.raises(ValueError, match="not parameters of the equations"):
        build_cycle(VccParams(), ("charge",))


def test_a_variant_trims_and_runs_as_a_plant_built_with_the_value(plant):
    variant = plant.with_parameters({"evaporator_ua_air": 300.0})
    reference = VccPlant(VccParams(evaporator={"ua_air": 300.0}, **UNCOMPILED),
                         parametric=False)
    declared = make_mbm(VccParams(evaporator={"ua_air": 300.0}))  # declared, not varied
    start = variant.trim(TARGETS)
    for other in (reference, declared):
        op = other.trim(TARGETS)
        assert relative(op.state[None], start.state[None]) < 1e-10
        np.testing.assert_allclose(op.outputs, start.outputs, rtol=1e-10, atol=1e-12)
    A, B = variant.linearize(start), reference.linearize(start)
    for name in ("A", "B", "Bd", "C", "D", "Dd"):
        assert relative(getattr(A, name), getattr(B, name)) < 1e-12, name
    x, y = open_loop(variant, start)
    x_ref, y_ref = open_loop(reference, start)
    assert relative(x, x_ref) < 1e-12 and relative(y, y_ref) < 1e-12
    assert not np.allclose(y, open_loop(plant, start)[1], rtol=1e-6)  # the value matters


def test_at_nominal_values_the_traces_of_the_constant_plant(plant, point):
    reference = VccPlant(VccParams(**UNCOMPILED), parametric=False)
    op = reference.trim(TARGETS)
    assert relative(op.state[None], point.state[None]) < 1e-10
    x, y = open_loop(plant, point)
    x_ref, y_ref = open_loop(reference, point)
    assert relative(x, x_ref) < 1e-12 and relative(y, y_ref) < 1e-12


def test_a_descriptor_variant_linearizes_as_the_constant_plant():
    variant = make_descriptor().with_parameters({"compressor_displacement": 170e-6,
                                                 "condenser_wall_heat_capacity": 2000.0})
    reference = VccPlant(VccParams(compressor={"displacement": 170e-6},
                                   condenser={"wall_heat_capacity": 2000.0}, **UNCOMPILED),
                         descriptor=True, parametric=False)
    start = variant.trim(TARGETS)
    A, B = variant.linearize(start), reference.linearize(start)
    for name in ("E", "A", "B", "Bd", "C"):
        assert relative(getattr(A, name), getattr(B, name)) < 1e-12, name


# shared code ----------------------------------------------------------------------------------

def test_variants_share_the_compiled_library(plant, monkeypatch):
    import acstudy_vcc.plant as vcc_plant
    plant.simulator(0.1)  # built (or loaded) once
    builds = []
    monkeypatch.setattr(vcc_plant, "compile_library",
                        lambda *args, **kwargs: builds.append(args[1]))
    variants = [plant.with_parameters({"condenser_ua_air": ua, "charge": charge})
                for ua, charge in ((600.0, 0.13), (800.0, 0.14), (900.0, 0.125))]
    variants.append(make_mbm(VccParams(evaporator={"alpha_two_phase": 3000.0})))
    for variant in variants:
        variant.simulator(0.1)
        assert variant._functions(0.1) is plant._functions(0.1)
    assert builds == []


# vcc-switched ----------------------------------------------------------------------------------

SWITCHED_VARIANT = {"condenser_ua_air": 900.0, "charge": 0.14,
                    "compressor_isentropic_efficiency_factor": 0.9}


@pytest.fixture(scope="module")
def switched():
    return make_switched()


def test_a_switched_variant_is_the_vcc_mbm_variant_in_its_running_mode(plant, switched):
    variant = switched.with_parameters(SWITCHED_VARIANT)
    assert variant.signals is switched.signals and variant.params.charge == 0.14
    op, mbm = variant.trim(TARGETS), plant.with_parameters(SWITCHED_VARIANT).trim(TARGETS)
    assert op.mode == RUNNING
    np.testing.assert_allclose(op.state, mbm.state, rtol=1e-10)
    d_s = np.r_[op.disturbances, 1.0, 1.0]  # clutch engaged, sigma 1
    y = np.asarray(variant.models[RUNNING].outputs(op.state, op.inputs, d_s)).ravel()
    np.testing.assert_allclose(y, op.outputs, rtol=1e-9)
    assert variant.charge(op.state) == pytest.approx(0.14, rel=1e-12)
    # the equalized (stopped) start holds the variant's charge too
    stopped = variant.trim({"Nc": 0.0, "alpha": 40.0}, {"T_ca_in": 303.15})
    assert variant.charge(stopped.state, stopped.mode) == pytest.approx(0.14, rel=1e-12)


@pytest.mark.slow
def test_a_switched_variant_runs_on_the_shared_code_and_keeps_its_charge(plant, switched):
    """Slow: the running mode's library takes about a minute to build on a fresh machine."""
    variant = switched.with_parameters(SWITCHED_VARIANT)
    mbm = plant.with_parameters(SWITCHED_VARIANT)
    start = variant.trim(TARGETS)
    assert variant.compiled(RUNNING) is switched.compiled(RUNNING)
    sim, reference = variant.simulator(0.1), mbm.simulator(0.1)
    sim.reset(start)
    reference.reset(start)
    for k in range(100):
        u = start.inputs * np.array([1 + 0.05 * math.sin(0.21 * k), 1.0])
        sim.advance(u, start.disturbances)
        reference.advance(u, start.disturbances)
        # vcc-switched refreshes L above a rate of 0.01 (vcc-mbm: 0.2): vcc-mbm's stale-L
        # error apart (1.3e-5), the same
        np.testing.assert_allclose(sim.outputs(u, start.disturbances),
                                   reference.outputs(u, start.disturbances), rtol=1e-4,
                                   atol=1e-12)
    assert sim.mode == RUNNING and not sim.events
    assert variant.charge(sim.state) == pytest.approx(0.14, rel=1e-12)


# physics --------------------------------------------------------------------------------------

def test_more_condenser_conductance_lowers_the_condensing_pressure(plant, point):
    pc = [plant.with_parameters({"condenser_ua_air": ua}).trim(TARGETS)["pc"]
          for ua in (500.0, 700.0, 1050.0)]
    assert pc[0] > point["pc"] > pc[2] and pc[1] == pytest.approx(point["pc"], rel=1e-12)


def test_more_charge_raises_subcooling_and_pressure(plant, point):
    low, high = (plant.with_parameters({"charge": m}).trim(TARGETS) for m in (0.12, 0.15))
    assert low["SC"] < point["SC"] < high["SC"] and low["pc"] < point["pc"] < high["pc"]
    for op, m in ((low, 0.12), (high, 0.15)):
        assert op["charge"] == pytest.approx(m, rel=1e-9)


def test_the_valve_coefficient_only_rescales_the_opening(plant, point):
    """The orifice flow is C_d alpha times the rest: at the same targets the state is the same
    and C_d alpha is constant."""
    for cd in (0.7, 0.9):
        op = plant.with_parameters({"valve_discharge_coefficient": cd}).trim(TARGETS)
        assert op["alpha"] * cd == pytest.approx(point["alpha"] * 0.8, rel=1e-9)
        np.testing.assert_allclose(op.state, point.state, rtol=1e-9)


def test_wall_heat_capacity_changes_the_dynamics_not_the_equilibrium(plant, point):
    heavy = plant.with_parameters({"evaporator_wall_heat_capacity": 2700.0,
                                   "condenser_wall_heat_capacity": 2700.0})
    op = heavy.trim(TARGETS)
    np.testing.assert_allclose(op.state, point.state, rtol=1e-9)
    slow = np.sort(np.abs(np.linalg.eigvals(heavy.linearize(op).A)))
    fast = np.sort(np.abs(np.linalg.eigvals(plant.linearize(point).A)))
    assert slow[0] < fast[0]  # the slowest (wall) mode is slower with heavier walls


# the command ----------------------------------------------------------------------------------

def test_params_command_lists_the_varying_parameters(capsys):
    assert main(["params", "vcc-mbm"]) == 0
    lines = capsys.readouterr().out.splitlines()
    row = next(line for line in lines if line.startswith("condenser_ua_air "))
    assert row.split()[:5] == ["condenser_ua_air", "W/K", "700", "140", "3500"]
    assert main(["params", "vcc-switched", "--json"]) == 0
    schema = json.loads(capsys.readouterr().out)
    assert schema["properties"]["charge"]["type"] == "number"  # the params' schema as before
    charge = next(p for p in schema["parameters"] if p["name"] == "charge")
    assert charge == {"name": "charge", "unit": "kg", "nominal": 0.133, "lower": 0.0665,
                      "upper": 0.1995, "description": charge["description"]}
    assert main(["params", "pid"]) == 0
    assert "varying parameters" not in capsys.readouterr().out
