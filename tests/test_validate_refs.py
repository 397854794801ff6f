"""References in params (plant signals, ModelRef capabilities, driven inputs) and strict types,
checked by the study validator before anything is built, on params models written here."""

import datetime
import math
import sys
import tomllib
from pathlib import Path

import pytest
from conftest import small_study
from pydantic import BaseModel, ConfigDict, model_validator

from acstudy import (BuildContext, DisturbanceRef, DrivenInputRef, InputRef, LpvGridModel,
                     ModelRef, OutputRef, PolytopicModel, StateRef, TrimScaledModel, hookimpl,
                     protocols)
from acstudy.plugins import default_registry, load_registry
from acstudy.study import StudyError, validate_study

STUDIES = Path(__file__).resolve().parents[1] / "studies"


class Leg(BaseModel):
    model_config = ConfigDict(extra="forbid")
    sensor: OutputRef
    actuators: tuple[DrivenInputRef, ...] = ()


class RefParams(BaseModel):
    """Signal references nested in models, tuples, table keys and unions."""

    model_config = ConfigDict(extra="forbid")
    legs: list[Leg]
    gains: dict[DisturbanceRef, float] = {}
    either: OutputRef | InputRef | None = None
    state: StateRef | None = None


class ModelParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    grid: ModelRef[LpvGridModel] | None = None
    trimmed: ModelRef[LpvGridModel, TrimScaledModel] | None = None
    either: ModelRef[PolytopicModel | LpvGridModel] | None = None
    any_model: ModelRef | None = None


class TypedParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    gain: float = 1.0
    count: int = 1
    on: bool = False
    box: tuple[float, float] = (0.0, 1.0)
    file: Path | None = None
    level: float | list[float] = 0.0  # a union: pydantic's errors name its members


class PercentParams(TypedParams):
    """TypedParams with a before-validator of its own (which sees the table as read)."""

    scaled: float = 1.0

    @model_validator(mode="before")
    @classmethod
    def _percent(cls, data):
        if isinstance(data, dict) and isinstance(data.get("scaled"), str):
            data = {**data, "scaled": float(data["scaled"].rstrip("%")) / 100}
        return data


@hookimpl
def acstudy_register_controllers(register):
    register("refs", lambda p, c: None, params=RefParams)
    register("models", lambda p, c: None, params=ModelParams)
    register("typed", lambda p, c: None, params=TypedParams)
    register("percent", lambda p, c: None, params=PercentParams)


@hookimpl
def acstudy_register_model_builders(register):
    register("grid-like", lambda p: None, provides=(LpvGridModel,))
    register("trimmed-grid", lambda p: None, provides=("LpvGridModel", "TrimScaledModel"))
    register("polytope-like", lambda p: None, provides=("PolytopicModel",))
    register("undeclared", lambda p: None)


@pytest.fixture(scope="module")
def registry():
    return load_registry(extra=(("refs", sys.modules[__name__]),))


def errors_of(registry, data, **kwargs) -> list[tuple[str, str]]:
    with pytest.raises(StudyError) as info:
        validate_study(data, Path("/tmp/s.toml"), registry, **kwargs)
    return info.value.errors


def with_controller(plugin: str, params: dict, models: dict | None = None) -> dict:
    data = small_study()
    data["controllers"]["c"] = {"plugin": plugin, "params": params}
    data["models"] = {name: {"plugin": builder} for name, builder in (models or {}).items()}
    return data


# -- signal references -------------------------------------------------------------------------

def test_signal_references_are_checked_against_the_plant_wherever_they_are(registry):
    # small_study's plant: state x, input u, output y, disturbance d
    data = with_controller("refs", {"legs": [{"sensor": "y"}, {"sensor": "z", "actuators": ["w"]}],
                                    "gains": {"q": 1.0}, "either": "x", "state": "h"})
    assert sorted(errors_of(registry, data)) == [
        ("controllers.c.params.either", "the plant has no output or input 'x' (it has: y, u)"),
        ("controllers.c.params.gains.q", "the plant has no disturbance 'q' (it has: d)"),
        ("controllers.c.params.legs.1.actuators.0", "the plant has no input 'w' (it has: u)"),
        ("controllers.c.params.legs.1.sensor", "the plant has no output 'z' (it has: y)"),
        ("controllers.c.params.state", "the plant has no state 'h' (it has: x)"),
    ]


def test_valid_signal_references_pass(registry):
    data = with_controller("refs", {"legs": [{"sensor": "y", "actuators": ["u"]}],
                                    "gains": {"d": 1.0}, "either": "u", "state": "x"})
    study = validate_study(data, Path("/tmp/s.toml"), registry)
    assert study.params["controllers.c"].legs[0].actuators == ("u",)


def test_an_input_driven_twice_is_refused_without_the_plant(registry):
    data = with_controller("refs", {"legs": [{"sensor": "y", "actuators": ["u"]},
                                             {"sensor": "y", "actuators": ["u"]}]})
    assert errors_of(registry, data, check_plant=False) == [
        ("controllers.c.params.legs.1.actuators.0",
         "input 'u' is already driven by controllers.c.params.legs.0.actuators.0: a component "
         "drives each input from one place")]


def test_a_sensor_named_twice_is_not_driving(registry):
    data = with_controller("refs", {"legs": [{"sensor": "y"}, {"sensor": "y"}]})
    validate_study(data, Path("/tmp/s.toml"), registry)


def test_a_shipped_study_with_a_misspelled_surface_names_the_output():
    data = tomllib.loads((STUDIES / "paper-global-tracking.toml").read_text())
    surfaces = data["controllers"]["smc"]["params"]["surfaces"]
    surfaces["sh"] = surfaces.pop("SH")
    data["controllers"]["hinf-lpv"]["params"]["disturbances"] = ["m_ea", "mca"]
    found = dict(errors_of(default_registry(), data))
    assert set(found) == {"controllers.smc.params.surfaces.sh",
                          "controllers.hinf-lpv.params.disturbances.1"}, found
    smc, hinf = found["controllers.smc.params.surfaces.sh"], \
        found["controllers.hinf-lpv.params.disturbances.1"]
    assert smc.startswith("the plant has no output 'sh' (it has: pe, pc, T_eo, SH, ") and \
        smc.endswith(") (did you mean 'SH'?)"), smc
    assert hinf.startswith("the plant has no disturbance 'mca' (it has: ") and \
        hinf.endswith(") (did you mean 'm_ca'?)"), hinf


# -- ModelRef capabilities ---------------------------------------------------------------------

@pytest.mark.parametrize("field, builder, needs", [
    ("grid", "polytope-like", "LpvGridModel"),
    ("trimmed", "grid-like", "TrimScaledModel"),
    ("trimmed", "polytope-like", "LpvGridModel and TrimScaledModel"),
])
def test_a_model_lacking_the_capability_is_refused(registry, field, builder, needs):
    data = with_controller("models", {field: "m"}, {"m": builder})
    provides = registry.get("model_builder", builder).provides
    assert errors_of(registry, data, check_plant=False) == [
        (f"controllers.c.params.{field}", f"names model 'm' ({builder}), which provides "
                                         f"{', '.join(provides)}; this field needs {needs}")]


@pytest.mark.parametrize("field, builder", [
    ("grid", "grid-like"), ("grid", "trimmed-grid"), ("trimmed", "trimmed-grid"),
    ("either", "polytope-like"), ("either", "grid-like"), ("any_model", "polytope-like"),
    ("grid", "undeclared"), ("trimmed", "undeclared"),  # declares nothing: not checked
])
def test_a_model_with_the_capability_or_undeclared_passes(registry, field, builder):
    study = validate_study(with_controller("models", {field: "m"}, {"m": builder}),
                           Path("/tmp/s.toml"), registry)
    assert study.model_refs["controllers.c"] == ["m"]


def test_model_ref_takes_capability_classes():
    assert ModelRef[LpvGridModel, TrimScaledModel].needs == (("LpvGridModel",),
                                                             ("TrimScaledModel",))
    assert ModelRef[PolytopicModel | LpvGridModel].needs == (("PolytopicModel", "LpvGridModel"),)
    assert ModelRef[LpvGridModel] is ModelRef[LpvGridModel]
    with pytest.raises(TypeError, match="takes capability classes"):
        ModelRef["LpvGridModel"]


@pytest.mark.parametrize("provides, kind, message", [
    (("LpvGrid",), "model_builder", "provides= takes capability classes"),
    ((LpvGridModel,), "controller", "provides= is for model builders"),
])
def test_bad_provides_declarations_mark_the_registration_broken(provides, kind, message):
    class Plugin:
        pass
    hook = f"acstudy_register_{kind}s"

    def register_all(register):
        register("bad", lambda *a: None, provides=provides)
    setattr(Plugin, hook, staticmethod(hookimpl(register_all)))
    registry = load_registry(extra=(("bad-provides", Plugin),))
    assert any(b.plugin == "bad-provides" and message in b.error for b in registry.broken), \
        registry.broken


def test_the_lpv_builders_provide_what_they_declare():
    """Each builder's declaration equals the capability Protocols its built model satisfies
    (runtime isinstance), on the analytic plant of test_lpv_builders."""
    from test_lpv_builders import build_grid
    registry = load_registry()
    grid = build_grid(dense={"y1": 5, "y2": 3})
    built = {"jacobian-grid": grid}
    for name, params in (("tp-polytope", {"source": "grid", "ranks": [2, 2],
                                          "keep_ranks": True}),
                         ("reduced-grid", {"source": "grid"})):
        component = registry.get("model_builder", name, code=True)
        built[name] = component.factory(component.params(**params)).build(
            BuildContext(None, {"grid": grid}))
    capabilities = ("LpvGridModel", "PolytopicModel", "TrimScaledModel", "ReportingModel")
    for name, model in built.items():
        satisfied = {c for c in capabilities if isinstance(model, getattr(protocols, c))}
        assert set(registry.get("model_builder", name).provides) == satisfied, name


# -- strict types in plugin params -------------------------------------------------------------

@pytest.mark.parametrize("plugin", ["typed", "percent"])
def test_arrays_fill_tuples_strings_paths_and_ints_are_floats(registry, plugin):
    data = with_controller(plugin, {"gain": 2, "count": 3, "on": True, "box": [1, 2],
                                    "file": "f.csv"} | ({"scaled": "50%"} if plugin == "percent"
                                                         else {}))
    params = validate_study(data, Path("/tmp/s.toml"), registry).params["controllers.c"]
    assert params.gain == 2.0 and type(params.gain) is float and params.count == 3
    assert params.box == (1.0, 2.0) and params.file == Path("f.csv") and params.on is True
    assert plugin == "typed" or params.scaled == 0.5


@pytest.mark.parametrize("key, value, message", [
    ("gain", "2", "Input should be a valid number (got '2')"),
    ("gain", True, "Input should be a valid number (got True)"),
    ("gain", datetime.date(2026, 1, 2), "Input should be a valid number (got the TOML date "
                                        "2026-01-02)"),
    ("count", 1.5, "Input should be a valid integer, got a number with a fractional part "
                   "(got 1.5)"),
    ("count", False, "Input should be a valid integer (got False)"),
    ("count", "3", "Input should be a valid integer (got '3')"),
    ("on", "yes", "Input should be a valid boolean (got 'yes')"),
    ("on", 1, "Input should be a valid boolean (got 1)"),
    ("box", [1, "2"], "Input should be a valid number (got '2')"),
    ("level", True, "Input should be a valid number (got True)"),
    ("level", datetime.time(7, 30), "Input should be a valid number (got the TOML time 07:30:00)"),
])
def test_lax_conversions_are_refused_with_the_key(registry, key, value, message):
    path = f"controllers.c.params.{key}" + (".1" if key == "box" else "")
    assert errors_of(registry, with_controller("typed", {key: value})) == [(path, message)]


def test_a_plugin_before_validator_keeps_the_number_checks_of_its_fields(registry):
    assert errors_of(registry, with_controller("percent", {"gain": "2", "scaled": "50%"})) == [
        ("controllers.c.params.gain", "Input should be a valid number (got '2')")]


def test_non_finite_params_are_still_refused_after_the_json_form(registry):
    assert errors_of(registry, with_controller("typed", {"gain": math.inf})) == [
        ("controllers.c.params.gain", "got inf: numbers must be finite")]
