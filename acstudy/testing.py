"""Contract checks a plugin author runs in their own tests (like scikit-learn's
``check_estimator``). Each raises AssertionError naming the broken rule.

    from acstudy.testing import check_controller
    def test_my_controller():
        check_controller(make_my_controller, MyParams(), plant)
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from tempfile import TemporaryDirectory

import numpy as np

from acstudy.protocols import (BuildContext, Controller, ControllerContext, DesignModel,
                               Linearization, ModelBuilder, OperatingPoint, Plant,
                               PlantSimulator, Signal)


def _check_signals(kind: str, signals: tuple[Signal, ...]) -> None:
    names = [s.name for s in signals]
    assert len(set(names)) == len(names), f"duplicate {kind} names: {names}"
    for s in signals:
        assert isinstance(s, Signal), f"{kind} entry {s!r} is not an acstudy.Signal"
        assert s.name.isidentifier(), f"{kind} name {s.name!r} is not an identifier"
        assert s.lower <= s.upper, f"{kind} {s.name}: lower limit above upper limit"


def check_plant(plant: Plant, targets: Mapping[str, float], *, sample_time: float = 0.1,
                steps: int = 20) -> OperatingPoint:
    """Checks signals, trim at ``targets`` (an equilibrium that meets them), linearization
    shapes, and that the simulator stays at the trimmed equilibrium and is deterministic."""
    assert isinstance(plant, Plant), "plant lacks signals/trim/linearize/simulator"
    s = plant.signals
    for kind in ("states", "inputs", "disturbances", "outputs"):
        _check_signals(kind, getattr(s, kind))
    point = plant.trim(dict(targets))
    assert isinstance(point, OperatingPoint), "trim must return an OperatingPoint"
    n, m, nd, p = (len(s.states), len(s.inputs), len(s.disturbances), len(s.outputs))
    for name, size in (("state", n), ("inputs", m), ("disturbances", nd), ("outputs", p)):
        assert np.shape(getattr(point, name)) == (size,), f"trim: {name} has wrong shape"
    for name, value in targets.items():
        assert np.isclose(point[name], value, rtol=1e-6, atol=1e-9), \
            f"trim: {name} = {point[name]} misses its target {value}"
    lin = plant.linearize(point)
    assert isinstance(lin, Linearization), "linearize must return a Linearization"
    nx = len(lin.states)
    for name, shape in (("A", (nx, nx)), ("B", (nx, m)), ("Bd", (nx, nd)), ("C", (p, nx)),
                        ("D", (p, m)), ("Dd", (p, nd))):
        assert np.shape(getattr(lin, name)) == shape, \
            f"linearize: {name} has shape {np.shape(getattr(lin, name))}, expected {shape}"
        assert np.all(np.isfinite(getattr(lin, name))), f"linearize: {name} is not finite"
    runs = []
    for _ in range(2):
        sim = plant.simulator(sample_time)
        assert isinstance(sim, PlantSimulator), "simulator lacks reset/advance/outputs/state"
        sim.reset(point)
        y0 = sim.outputs(point.inputs, point.disturbances)
        assert np.allclose(y0, point.outputs, rtol=1e-6, atol=1e-9), \
            "simulator outputs at the trimmed state differ from the trim's outputs"
        for _ in range(steps):
            sim.advance(point.inputs, point.disturbances)
        runs.append(np.array(sim.state))
    scale = np.maximum(np.abs(point.state), 1.0)
    assert np.all(np.abs(runs[0] - point.state) <= 1e-5 * scale), \
        "simulator drifts away from the trimmed equilibrium"
    assert np.array_equal(runs[0], runs[1]), "simulator is not deterministic"
    return point


def check_controller(factory: Callable[..., Controller], params, plant: Plant,
                     targets: Mapping[str, float], *, tracked: tuple[str, ...] | None = None,
                     models: Mapping[str, DesignModel] | None = None,
                     sample_time: float = 0.1, steps: int = 50) -> None:
    """Builds the controller for ``plant``, runs it in closed loop from the trim at ``targets``
    with references at the trimmed outputs, and checks shapes, finiteness, ``internals``,
    bumpless start, and that ``reset`` makes it reproduce the same sequence."""
    point = plant.trim(dict(targets))
    s = plant.signals
    tracked = tuple(t for t in targets if t in s.names("outputs")) if tracked is None \
        else tracked
    context = ControllerContext(plant=plant, signals=s, tracked=tracked,
                                models=models or {}, sample_time=sample_time, point=point)
    controller = factory(params, context)
    assert isinstance(controller, Controller), \
        "controller lacks internal_signals/reset/step/applied/internals"
    _check_signals("internal signal", tuple(controller.internal_signals))
    references = np.array([point[name] for name in tracked])
    lower = np.array([sig.lower for sig in s.inputs])
    upper = np.array([sig.upper for sig in s.inputs])
    sequences = []
    for _ in range(2):
        sim = plant.simulator(sample_time)
        sim.reset(point)
        controller.reset(point)
        commands = []
        for k in range(steps):
            y = sim.outputs(point.inputs, point.disturbances)
            u = np.asarray(controller.step(k * sample_time, y, references), dtype=float)
            assert u.shape == (len(s.inputs),), f"step returned shape {u.shape}"
            assert np.all(np.isfinite(u)), f"step returned non-finite inputs {u}"
            if k == 0:
                assert np.allclose(u, point.inputs, rtol=1e-6, atol=1e-6), \
                    f"not bumpless: first command {u} vs operating inputs {point.inputs}"
            applied = np.clip(u, lower, upper)
            controller.applied(applied)
            internals = np.asarray(controller.internals(), dtype=float)
            assert internals.shape == (len(controller.internal_signals),), \
                "internals() does not match internal_signals"
            sim.advance(applied, point.disturbances)
            commands.append(u)
        sequences.append(np.array(commands))
    assert np.array_equal(sequences[0], sequences[1]), "reset does not restore the controller"


def check_model_builder(builder: ModelBuilder, plant: Plant,
                        models: Mapping[str, DesignModel] | None = None,
                        equal: Callable[[DesignModel, DesignModel], bool] | None = None
                        ) -> DesignModel:
    """Builds a model, saves it, loads it back; ``equal`` (if given) must hold for the pair.
    Checks that saving writes no pickle (every .npz loads with allow_pickle=False)."""
    assert isinstance(builder, ModelBuilder), "builder lacks build/load"
    model = builder.build(BuildContext(plant, models or {}))
    assert isinstance(model, DesignModel), "built model lacks save(directory)"
    with TemporaryDirectory() as tmp:
        directory = Path(tmp)
        model.save(directory)
        for path in directory.rglob("*.npz"):
            with np.load(path, allow_pickle=False) as data:
                for key in data.files:
                    data[key]
        loaded = builder.load(directory)
    if equal is not None:
        assert equal(model, loaded), "the loaded model differs from the saved one"
    return model
