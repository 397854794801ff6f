"""`acstudy schema` with every component's params, and `acstudy params` (types, units, defaults),
checked with an independent JSON-schema validator and against a params model written here."""

import json
import sys
import tomllib
from pathlib import Path

import jsonschema
import pytest
from pydantic import BaseModel, ConfigDict, Field

from acstudy import ModelRef, hookimpl
from acstudy.cli import main
from acstudy.describe import (component_schema, embed_components, field_docs, params_text,
                              study_schema)
from acstudy.plugins import load_registry

STUDIES = sorted((Path(__file__).resolve().parents[1] / "studies").glob("*.toml"))


class Leg(BaseModel):
    model_config = ConfigDict(extra="forbid")
    length: float = Field(description="Leg length, m.")


class ChairParams(BaseModel):
    """A chair."""

    model_config = ConfigDict(extra="forbid")
    model: ModelRef = Field(description="The design model it sits on.")
    height: float = Field(0.45, gt=0, description="Seat height, m (floor to seat).")
    mass: float = Field(6.0, json_schema_extra={"unit": "kg"}, description="How heavy.")
    legs: list[Leg] = Field(default_factory=list, description="One per leg.")
    style: str = Field("plain", description="Style, in words.")
    stiffness: float = Field(1.0, description="Weight on the squared error, 1/%^2.")
    weight: float = Field(1.0, description="Weight, 1/(K s)^2 (not parsed: spaces).")


@hookimpl
def acstudy_register_controllers(register):
    register("chair", lambda params, context: None, params=ChairParams, summary="a chair")


@pytest.fixture(scope="module")
def registry():
    return load_registry(extra=(("chairs", sys.modules[__name__]),))


@pytest.fixture(scope="module")
def validator(registry):
    schema = embed_components(study_schema(), registry)
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def errors(validator, data):
    return sorted((".".join(map(str, e.absolute_path)), e.message) for e in
                  validator.iter_errors(data))


@pytest.mark.parametrize("path", STUDIES, ids=lambda p: p.name)
def test_every_shipped_study_is_valid_under_the_embedded_schema(validator, path):
    assert errors(validator, tomllib.loads(path.read_text())) == []


def test_component_params_are_checked_by_plugin_name(validator):
    data = tomllib.loads((STUDIES[0].parent / "paper-global-tracking.toml").read_text())
    data["plant"]["params"]["evaporator"] = {"volume": "big"}
    data["controllers"]["pid"]["params"]["loops"][0]["kpp"] = 1.0
    data["controllers"]["sit"] = {"plugin": "chair", "params": {"height": 0.4}}
    data["scenarios"]["global-tracking"]["references"]["SH"] = {"kind": "constant", "valu": 8}
    data["metrics"] = {"settling_time": {"band_fraction": -1}}
    found = errors(validator, data)
    paths = {path for path, _ in found}
    assert "plant.params.evaporator.volume" in paths
    assert ("controllers.pid.params.loops.0",
            "Additional properties are not allowed ('kpp' was unexpected)") in found
    assert ("controllers.sit.params", "'model' is a required property") in found
    assert ("scenarios.global-tracking.references.SH", "'value' is a required property") in found
    assert "metrics" in paths
    data["metrics"] = {"no-such-metric": {}}
    data["controllers"]["sit"]["plugin"] = "no-such-controller"
    found = {path for path, _ in errors(validator, data)}
    assert {"metrics", "controllers.sit.plugin"} <= found


def test_field_docs_give_types_units_defaults_and_nested_fields():
    docs = {d.path: d for d in field_docs(ChairParams)}
    assert (docs["model"].type, docs["model"].required) == ("ModelRef", True)
    assert (docs["height"].type, docs["height"].unit, docs["height"].default) == (
        "float", "m", "0.45")
    assert docs["mass"].unit == "kg"
    assert docs["style"].unit == ""  # "in words" is not a unit
    assert (docs["stiffness"].unit, docs["weight"].unit) == ("1/%^2", "")
    assert (docs["legs"].type, docs["legs"].default) == ("list[Leg]", "[]")
    assert (docs["legs[].length"].unit, docs["legs[].length"].required) == ("m", True)


def test_a_params_model_that_does_not_import_is_reported(registry):
    import dataclasses
    broken = dataclasses.replace(registry.get("controller", "chair"),
                                 params_ref="no_such_module_xyz:Params")
    assert params_text(broken).splitlines()[1].startswith(
        "params unavailable: ModuleNotFoundError: No module named 'no_such_module_xyz'")
    assert component_schema(broken, {})["description"].startswith("params unavailable: ")


def test_params_text_of_a_registered_component(registry):
    text = params_text(registry.get("controller", "chair"))
    assert text.splitlines()[0].startswith("controller 'chair' ((extra) 0): a chair")
    row = next(line for line in text.splitlines() if line.startswith("height "))
    assert row.split()[:4] == ["height", "float", "m", "0.45"]


def test_params_command(capsys):
    assert main(["params", "pulse"]) == 0
    period = next(line for line in capsys.readouterr().out.splitlines()
                  if line.startswith("period "))
    assert period.split()[:4] == ["period", "float", "s", "(required)"]
    assert main(["params", "pulse", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["required"] == ["base", "amplitude", "period",
                                                               "width"]
    assert main(["params", "no-such-thing"]) == 2
    assert capsys.readouterr().err.startswith("no component named 'no-such-thing' (installed: ")
    assert main(["params", "pulce"]) == 2
    assert capsys.readouterr().err.startswith("no component named 'pulce' (did you mean 'pulse'? ")
    assert main(["params", "pulse", "--kind", "gadget"]) == 2
    assert capsys.readouterr().err.startswith("--kind gadget: expected one of plant, ")
