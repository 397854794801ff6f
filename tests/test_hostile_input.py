"""Hostile input: a corpus of bad study files, data files and command lines.

Each case goes through the ``acstudy`` entry point and must give exit 2 with one clean line
(``FILE: key: message``) naming what is wrong, no traceback, and nothing written anywhere (the
output directory is not even created). The base is studies/lti-demo.toml (fast to validate).
"""

from __future__ import annotations

import copy
import datetime
import math
import os
import time
import tomllib
import zipfile
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from acstudy.cli import main
from acstudy.cache import result_path

BASE = tomllib.loads((Path(__file__).parents[1] / "studies" / "lti-demo.toml").read_text())
PLANT = BASE["plant"]["params"]
TABLE = {"kind": "table", "file": "ref.csv", "value_column": "y"}


def cli(argv: list[str], capsys) -> tuple[int, str]:
    """Exit code and everything printed."""
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse
        code = exc.code
    captured = capsys.readouterr()
    return code, captured.out + captured.err


# -- study mutations: each returns the changed study; files it names are written by `files` ---

def at(path: str, value):
    """Set the key at the dotted ``path`` (integers index lists)."""
    def change(study):
        *parents, last = [int(p) if p.isdigit() else p for p in path.split(".")]
        target = study
        for part in parents:
            target = target[part]
        target[last] = value
    return change


def rename(section: str, old: str, new: str):
    def change(study):
        study[section] = {(new if k == old else k): v for k, v in study[section].items()}
    return change


def add(section: str, name: str, copy_of: str):
    def change(study):
        study[section][name] = copy.deepcopy(study[section][copy_of])
    return change


def npz(**arrays):
    def write(path: Path):
        np.savez(path, **arrays)
    return write


def file_plant(name: str = "plant.npz"):
    """The lti plant's matrices from ``name`` instead of inline."""
    def change(study):
        params = study["plant"]["params"]
        for key in ("A", "B", "C", "D", "Bd", "Dd"):
            params.pop(key)
        params["file"] = name
    return change


def good_npz() -> dict[str, np.ndarray]:
    return {k: np.array(PLANT[k], dtype=float) for k in ("A", "B", "C", "D", "Bd", "Dd")}


def truncated_npz(path: Path):
    np.savez(path, **good_npz())
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def object_npz(path: Path):
    arrays = good_npz()
    arrays["A"] = np.array([{"a": 1}, None], dtype=object)
    np.savez(path, **arrays)  # allow_pickle is the default when saving


def bad_member_npz(path: Path):
    """A zip whose member is not a .npy file."""
    with zipfile.ZipFile(path, "w") as archive:
        for key in ("A", "B", "C", "D"):
            archive.writestr(f"{key}.npy", b"not an array")


def with_nan(key: str):
    def write(path: Path):
        arrays = good_npz()
        arrays[key][0, 0] = math.nan
        np.savez(path, **arrays)
    return write


def without(key: str):
    def write(path: Path):
        arrays = good_npz()
        arrays.pop(key)
        np.savez(path, **arrays)
    return write


def zero_d(path: Path):
    np.savez(path, **{k: np.array(1.0) for k in ("A", "B", "C", "D", "Bd", "Dd")})


def npy_instead(path: Path):
    with open(path, "wb") as handle:
        np.save(handle, np.eye(4))


def table(csv: str | bytes | None, **extra):
    """references.y1 of scenario "steps" from ref.csv holding ``csv`` (None: not written)."""
    def change(study):
        study["scenarios"]["steps"]["references"]["y1"] = {**TABLE, **extra}
    files = {} if csv is None else {"ref.csv": csv}
    return change, files


def design_models(estimator: tuple[str, str, dict]):
    """A jacobian-grid on y1, its TP polytope and its reduction, and estimator (name, plugin,
    params)."""
    def change(study):
        study["models"] = {
            "grid": {"plugin": "jacobian-grid",
                     "params": {"scheduling": ["y1"], "trim": {"y1": [0.0, 1.0, 3]}}},
            "tp": {"plugin": "tp-polytope", "params": {"source": "grid"}},
            "reduced": {"plugin": "reduced-grid", "params": {"source": "grid"}}}
        name, plugin, params = estimator
        study["estimators"] = {name: {"plugin": plugin, "params": params}}
    return change


def deep(depth: int) -> str:
    return 'schema = 1\nname = "deep"\nx = ' + "[" * depth + "]" * depth + "\n"


# name -> (change, files {name: content or writer}, key path, message fragment)
STUDY_CASES = {
    # names that become paths or keys
    "controller-absolute-path": (rename("controllers", "pid-aggressive", "/elsewhere/CTL"), {},
                                 "controllers", "is not a valid name"),
    "controller-dotdot": (rename("controllers", "pid-aggressive", "../up"), {}, "controllers",
                          "is not a valid name"),
    "controller-dot": (rename("controllers", "pid-aggressive", "pid.aggressive"), {},
                       "controllers", "is not a valid name"),
    "controller-double-dash": (rename("controllers", "pid-aggressive", "pid--x"), {},
                               "controllers", "never doubled"),
    "controller-case-collision": (add("controllers", "PID-aggressive", "pid-aggressive"), {},
                                  "controllers.PID-aggressive", "only in letter case"),
    "scenario-nul": (rename("scenarios", "steps", "st\x00eps"), {}, "scenarios",
                     "is not a valid name"),
    "scenario-newline": (rename("scenarios", "steps", "st\neps"), {}, "scenarios",
                         "is not a valid name"),
    "scenario-long": (rename("scenarios", "steps", "s" * 300), {}, "scenarios",
                      "is not a valid name"),
    "scenario-empty": (rename("scenarios", "steps", ""), {}, "scenarios", "is not a valid name"),
    "scenario-non-ascii": (rename("scenarios", "steps", "stéps"), {}, "scenarios",
                           "is not a valid name"),
    "model-slash": (at("models", {"a/b": {"plugin": "jacobian-grid"}}), {}, "models",
                    "is not a valid name"),
    "study-name-dotdot": (at("name", "../evil"), {}, "name", "is not a valid name"),
    "study-name-dot": (at("name", "."), {}, "name", "is not a valid name"),
    "study-name-not-string": (at("name", 5), {}, "name", "valid string"),
    "signal-key-slash": (at("scenarios.steps.noise", {"y1/x": {"std": 0.1}}), {},
                         "scenarios.steps.noise", "is not a valid name"),
    "plant-signal-slash": (at("plant.params.states.0.name", "h/1"), {},
                           "plant.params.states.0.name", "is not a valid name"),
    "plant-signal-twice": (at("plant.params.outputs.1.name", "y1"), {}, "plant.params",
                           "more than once"),
    "run-controller-twice": (at("run.controllers", ["pid-simc", "pid-simc"]), {},
                             "run.controllers.1", "listed twice"),
    "run-scenarios-empty": (at("run.scenarios", []), {}, "run.scenarios", "at least 1 item"),
    # numbers: finite, in range
    "duration-inf": (at("scenarios.steps.duration", math.inf), {}, "scenarios.steps.duration",
                     "finite number"),
    "duration-nan": (at("scenarios.steps.duration", math.nan), {}, "scenarios.steps.duration",
                     "finite number"),
    "duration-huge": (at("scenarios.steps.duration", 1e12), {}, "scenarios.steps",
                      "samples per run"),
    "sample-time-tiny": (at("scenarios.steps.sample_time", 1e-300), {}, "scenarios.steps",
                         "samples per run"),
    "sample-time-over-duration": (at("scenarios.steps.sample_time", 700.0), {},
                                  "scenarios.steps", "exceeds duration"),
    "wall-time-inf": (at("scenarios.steps.wall_time_limit", math.inf), {},
                      "scenarios.steps.wall_time_limit", "finite number"),
    "step-time-nan": (at("scenarios.steps.references.y1.steps", [[math.nan, 1.0]]), {},
                      "scenarios.steps.references.y1.steps.0.0", "finite"),
    "step-value-inf": (at("scenarios.steps.references.y1.steps", [[50.0, math.inf]]), {},
                       "scenarios.steps.references.y1.steps.0.1", "finite"),
    "step-times-unordered": (at("scenarios.steps.references.y1.steps",
                                [[50.0, 1.0], [10.0, 0.0]]), {},
                             "scenarios.steps.references.y1.steps", "non-decreasing"),
    "ramp-corner-nan": (at("scenarios.steps.references.y2.points", [[0.0, 0.0], [math.nan, 1.0]]),
                        {}, "scenarios.steps.references.y2.points.1.0", "finite"),
    "ramp-corner-inf-value": (at("scenarios.steps.references.y2.points.1.1", -math.inf), {},
                              "scenarios.steps.references.y2.points.1.1", "finite"),
    "noise-std-negative": (at("scenarios.steps.noise.y1.std", -1.0), {},
                           "scenarios.steps.noise.y1.std", "greater than or equal to 0"),
    "noise-std-nan": (at("scenarios.steps.noise.y1.std", math.nan), {},
                      "scenarios.steps.noise.y1.std", "finite"),
    "noise-std-inf": (at("scenarios.steps.noise.y1.std", math.inf), {},
                      "scenarios.steps.noise.y1.std", "finite"),
    "pulse-amplitude-nan": (at("scenarios.inflow-pulse.disturbances.q1.amplitude", math.nan), {},
                            "scenarios.inflow-pulse.disturbances.q1.amplitude", "finite"),
    "pulse-start-inf": (at("scenarios.inflow-pulse.disturbances.q1.start", math.inf), {},
                        "scenarios.inflow-pulse.disturbances.q1.start", "finite"),
    "sine-amplitude-inf": (at("scenarios.steps.references.y2",
                              {"kind": "sine", "amplitude": math.inf, "period": 10.0}), {},
                           "scenarios.steps.references.y2.amplitude", "finite"),
    "constant-overflow": (at("scenarios.steps.references.y2", {"kind": "constant",
                                                               "value": 1e400}), {},
                          "scenarios.steps.references.y2.value", "finite"),
    "index-weight-nan": (at("index", {"IAE": math.nan}), {}, "index.IAE", "finite"),
    "index-weight-negative": (at("index", {"IAE": -1.0}), {}, "index.IAE",
                              "greater than or equal to 0"),
    "index-weights-zero": (at("index", {"IAE": 0.0, "IAVU": 0.0}), {}, "index",
                           "at least one weight must be positive"),
    "pid-gain-nan": (at("controllers.pid-aggressive.params.loops.0.kp", math.nan), {},
                     "controllers.pid-aggressive.params.loops.0.kp", "finite"),
    "pid-ti-inf": (at("controllers.pid-aggressive.params.loops.0.ti", math.inf), {},
                   "controllers.pid-aggressive.params.loops.0.ti", "finite"),
    "initial-nan": (at("scenarios.steps.initial", {"y1": math.nan, "y2": 0.0}), {},
                    "scenarios.steps.initial.y1", "finite"),
    "lti-matrix-nan": (at("plant.params.A.0.0", math.nan), {}, "plant.params.A.0.0", "finite"),
    "lti-matrix-inf": (at("plant.params.B.1.1", math.inf), {}, "plant.params.B.1.1", "finite"),
    "lti-limit-nan": (at("plant.params.inputs.0.upper", math.nan), {},
                      "plant.params.inputs.0.upper", "finite"),
    "lti-limits-crossed": (at("plant.params.inputs.0.lower", 5.0), {}, "plant.params.inputs.0",
                           "exceeds upper"),
    "lti-ragged-matrix": (at("plant.params.A.1", [0.0]), {}, "plant.params",
                          "rows have different lengths"),
    "seed-negative": (at("run.seeds", [-1]), {}, "run.seeds.0", "greater than or equal to 0"),
    "seed-2-32": (at("run.seeds", [2**32]), {}, "run.seeds.0", "less than 4294967296"),
    "seed-2-64": (at("run.seeds", [2**64]), {}, "run.seeds.0", "less than 4294967296"),
    "seed-fractional": (at("run.seeds", [1.5]), {}, "run.seeds.0", "valid integer (got 1.5)"),
    "study-seed-2-32": (at("seed", 2**32), {}, "seed", "less than 4294967296"),
    # types are strict: a string, a bool or a TOML date is not a number (an integer is a float)
    "duration-string": (at("scenarios.steps.duration", "600"), {}, "scenarios.steps.duration",
                        "Input should be a valid number (got '600')"),
    "duration-bool": (at("scenarios.steps.duration", True), {}, "scenarios.steps.duration",
                      "Input should be a valid number (got True)"),
    "duration-date": (at("scenarios.steps.duration", datetime.date(2026, 12, 24)), {},
                      "scenarios.steps.duration", "valid number (got the TOML date 2026-12-24)"),
    "pid-tau-c-string": (at("controllers.pid-simc.params.loops.0.tau_c", "20"), {},
                         "controllers.pid-simc.params.loops.0.tau_c",
                         "Input should be a valid number (got '20')"),
    "pid-kp-bool": (at("controllers.pid-aggressive.params.loops.1.kp", True), {},
                    "controllers.pid-aggressive.params.loops.1.kp",
                    "Input should be a valid number (got True)"),
    "pid-tau-c-time": (at("controllers.pid-simc.params.loops.0.tau_c", datetime.time(0, 0, 20)),
                       {}, "controllers.pid-simc.params.loops.0.tau_c",
                       "valid number (got the TOML time 00:00:20)"),
    "pid-ti-date-time": (at("controllers.pid-aggressive.params.loops.0.ti",
                            datetime.datetime(2026, 12, 24, 7, 0)), {},
                         "controllers.pid-aggressive.params.loops.0.ti",
                         "valid number (got the TOML date-time 2026-12-24T07:00:00)"),
    "seeds-bool": (at("run.seeds", [True, 0]), {}, "run.seeds.0",
                   "Input should be a valid integer (got True)"),
    "study-seed-bool": (at("seed", True), {}, "seed", "Input should be a valid integer (got True)"),
    "constant-string": (at("scenarios.steps.references.y2", {"kind": "constant", "value": "1"}),
                        {}, "scenarios.steps.references.y2.value",
                        "Input should be a valid number (got '1')"),
    "lti-matrix-bool": (at("plant.params.A.0.0", True), {}, "plant.params.A.0.0",
                        "Input should be a valid number (got True)"),
    "baseline-string": (at("controllers.pid-simc.baseline", "yes"), {},
                        "controllers.pid-simc.baseline", "valid boolean (got 'yes')"),
    # signals named by params are the plant's; an input is driven from one place
    "pid-unknown-output": (at("controllers.pid-simc.params.loops.0.output", "yy1"), {},
                           "controllers.pid-simc.params.loops.0.output",
                           "the plant has no output 'yy1' (it has: y1, y2) (did you mean 'y1'?)"),
    "pid-input-is-an-output": (at("controllers.pid-aggressive.params.loops.1.input", "y2"), {},
                               "controllers.pid-aggressive.params.loops.1.input",
                               "the plant has no input 'y2' (it has: v1, v2)"),
    "pid-input-twice": (at("controllers.pid-simc.params.loops.1.input", "v1"), {},
                        "controllers.pid-simc.params.loops.1.input",
                        "input 'v1' is already driven by controllers.pid-simc.params.loops.0.input"),
    "pid-tuning-point-unknown": (at("controllers.pid-simc.params.tuning_point", {"y1": 0.0,
                                                                                 "q1": 0.0}),
                                 {}, "controllers.pid-simc.params.tuning_point.q1",
                                 "the plant has no output or input 'q1' (it has: y1, y2, v1, v2)"),
    # a model named by a ModelRef[...] field has the capability the field needs
    "kalman-on-a-polytope": (design_models(("kf", "kalman", {"model": "tp"})), {},
                             "estimators.kf.params.model",
                             "names model 'tp' (tp-polytope), which provides PolytopicModel, "
                             "ReportingModel; this field needs LpvGridModel"),
    "ekf-on-a-reduced-grid": (design_models(("kf", "ekf", {"model": "reduced"})), {},
                              "estimators.kf.params.model",
                              "names model 'reduced' (reduced-grid), which provides "
                              "LpvGridModel, ReportingModel; this field needs TrimScaledModel"),
    "study-seed-negative": (at("seed", -3), {}, "seed", "greater than or equal to 0"),
    # files named by a study: table CSV
    "table-directory": (*table(None, file="."), "scenarios.steps.references.y1.file",
                        "is a directory"),
    "table-missing": (*table(None, file="nope.csv"), "scenarios.steps.references.y1.file",
                      "file not found"),
    "table-outside-dotdot": (*table(None, file="../ref.csv"),
                             "scenarios.steps.references.y1.file", "outside the study's folder"),
    "table-outside-absolute": (*table(None, file="/etc/passwd"),
                               "scenarios.steps.references.y1.file",
                               "outside the study's folder"),
    "table-binary": (*table(bytes(range(256)) * 8), "scenarios.steps.references.y1.file",
                     "is a binary file, not a CSV table"),
    "table-latin1": (*table("time_s,y\n0,0\n".encode() + b"10,\xe9\n"),
                     "scenarios.steps.references.y1.file", "is not a UTF-8 text CSV file"),
    "table-empty": (*table(""), "scenarios.steps.references.y1.file", "is empty"),
    "table-blank-lines": (*table("\n\n  \n"), "scenarios.steps.references.y1.file", "is empty"),
    "table-header-only": (*table("time_s,y\n"), "scenarios.steps.references.y1.file",
                          "no data rows"),
    "table-nan-time": (*table("time_s,y\n0,0\nnan,1\n20,1\n"),
                       "scenarios.steps.references.y1.file",
                       "line 3, column 'time_s': 'nan' is not a finite number"),
    "table-empty-value": (*table("time_s,y\n0,0\n10,\n20,1\n"),
                          "scenarios.steps.references.y1.file",
                          "line 3, column 'y': an empty cell is not a finite number"),
    "table-inf-value": (*table("time_s,y\n0,0\n10,inf\n"), "scenarios.steps.references.y1.file",
                        "line 3, column 'y'"),
    "table-non-numeric": (*table("time_s,y\n0,0\n10,high\n"),
                          "scenarios.steps.references.y1.file", "'high' is not a finite number"),
    "table-non-monotone": (*table("time_s,y\n0,0\n20,1\n10,2\n"),
                           "scenarios.steps.references.y1.file",
                           "line 4: time 10 does not follow 20"),
    "table-repeated-time": (*table("time_s,y\n0,0\n10,1\n10,2\n"),
                            "scenarios.steps.references.y1.file", "must increase strictly"),
    "table-missing-column": (*table("time_s,z\n0,0\n"), "scenarios.steps.references.y1.file",
                             "no column 'y' (columns: time_s, z)"),
    "table-ragged": (*table("time_s,y\n0,0\n1,2,3,4\n"), "scenarios.steps.references.y1.file",
                     "not a CSV table"),
    "table-scale-nan": (*table("time_s,y\n0,0\n", scale=math.nan),
                        "scenarios.steps.references.y1.scale", "finite"),
    # files named by a study: the lti plant's .npz
    "npz-truncated": (file_plant(), {"plant.npz": truncated_npz}, "plant.params.file",
                      "cannot be read as an .npz archive"),
    "npz-empty": (file_plant(), {"plant.npz": b""}, "plant.params.file",
                  "cannot be read as an .npz archive"),
    "npz-text": (file_plant(), {"plant.npz": "A = 1\n"}, "plant.params.file",
                 "cannot be read as an .npz archive"),
    "npz-is-npy": (file_plant(), {"plant.npz": npy_instead}, "plant.params.file",
                   "holds a single array (.npy)"),
    "npz-0d": (file_plant(), {"plant.npz": zero_d}, "plant.params.file",
               "A is a 0-d array, expected a matrix"),
    "npz-object": (file_plant(), {"plant.npz": object_npz}, "plant.params.file",
                   "array A cannot be read"),
    "npz-strings": (file_plant(), {"plant.npz": npz(**{**good_npz(), "A": np.array([["a"]])})},
                    "plant.params.file", "<U1 values, not real numbers"),
    "npz-complex": (file_plant(), {"plant.npz": npz(**{**good_npz(),
                                                       "A": np.eye(4) * (1 + 1j)})},
                    "plant.params.file", "complex128 values, not real numbers"),
    "npz-bad-member": (file_plant(), {"plant.npz": bad_member_npz}, "plant.params.file",
                       "member A is not a .npy array"),
    "npz-nan": (file_plant(), {"plant.npz": with_nan("B")}, "plant.params.file",
                "B has non-finite entries"),
    "npz-missing-matrix": (file_plant(), {"plant.npz": without("C")}, "plant.params",
                           "matrix C is missing"),
    "npz-extra-array": (file_plant(), {"plant.npz": npz(**good_npz(), E=np.eye(2))},
                        "plant.params.file", "unknown arrays E"),
    "npz-and-inline": (at("plant.params.file", "plant.npz"), {"plant.npz": npz(**good_npz())},
                       "plant.params", "either file or the matrices"),
    "npz-directory": (file_plant("."), {}, "plant.params.file", "is a directory"),
    "npz-outside": (file_plant("../plant.npz"), {}, "plant.params.file",
                    "outside the study's folder"),
}


def _write_case(tmp_path: Path, case: str) -> Path:
    change, files, _, _ = STUDY_CASES[case]
    study_dir = tmp_path / "study"
    study_dir.mkdir()
    study = copy.deepcopy(BASE)
    change(study)
    for name, content in files.items():
        target = study_dir / name
        if callable(content):
            content(target)
        elif isinstance(content, bytes):
            target.write_bytes(content)
        else:
            target.write_text(content)
    path = study_dir / "study.toml"
    path.write_text(tomli_w.dumps(study))
    return path


def _files(root: Path) -> set[Path]:
    return {p for p in root.rglob("*")}


def _assert_one_clean_line(output: str, path: Path | str, key: str, fragment: str) -> None:
    lines = output.strip().splitlines()
    assert len(lines) == 1, output
    assert "Traceback" not in output
    assert lines[0].startswith(f"{path}: {key}: "), output
    assert fragment in lines[0], output


@pytest.mark.parametrize("case", sorted(STUDY_CASES))
def test_bad_study_is_refused_by_validate(case, tmp_path, capsys):
    path = _write_case(tmp_path, case)
    _, _, key, fragment = STUDY_CASES[case]
    before = _files(tmp_path)
    code, output = cli(["validate", str(path)], capsys)
    assert code == 2, output
    _assert_one_clean_line(output, path, key, fragment)
    assert _files(tmp_path) == before


@pytest.mark.parametrize("case", ["controller-absolute-path", "scenario-nul", "study-name-dotdot",
                                  "duration-inf", "seed-2-64", "table-non-monotone",
                                  "npz-truncated", "duration-string", "pid-tau-c-string",
                                  "pid-unknown-output", "pid-input-twice",
                                  "kalman-on-a-polytope"])
def test_bad_study_is_refused_by_run_and_nothing_is_written(case, tmp_path, capsys,
                                                             monkeypatch):
    path = _write_case(tmp_path, case)
    _, _, key, fragment = STUDY_CASES[case]
    monkeypatch.chdir(tmp_path)
    before = _files(tmp_path)
    code, output = cli(["run", str(path), "-o", str(tmp_path / "out")], capsys)
    assert code == 2, output
    _assert_one_clean_line(output, path, key, fragment)
    assert _files(tmp_path) == before


# -- study files that are not TOML studies ----------------------------------------------------

def _raw(content: bytes):
    def make(tmp_path: Path) -> Path:
        path = tmp_path / "study.toml"
        path.write_bytes(content)
        return path
    return make


READ_CASES = {
    "directory": (lambda tmp: tmp, "is a directory"),
    "missing": (lambda tmp: tmp / "none.toml", "file not found"),
    "device": (lambda tmp: Path("/dev/zero"), "is not a regular file"),
    "nested-5000": (_raw(deep(5000).encode()), "nested more than 32 deep"),
    "nested-100": (_raw(deep(100).encode()), "nested more than 32 deep"),
    "invalid-utf8": (_raw(b'schema = 1\nname = "caf\xe9"\n'),
                     "not UTF-8 text (byte 0xe9 at offset 22)"),
    "nul-byte": (_raw(b'schema = 1\nname = "a\x00"\n'), "TOML syntax error"),
    "huge-integer": (_raw(b"schema = 1\nseed = " + b"9" * 5000 + b"\n"), "TOML value error"),
    "syntax": (_raw(b"schema = 1\n[plant\n"), "TOML syntax error"),
    "top-level-array": (_raw(b"schema = [1, 2]\n"), "schema: Input should be 1 or 2"),
}


@pytest.mark.parametrize("command", ["validate", "run"])
@pytest.mark.parametrize("case", sorted(READ_CASES))
def test_unreadable_study_file(case, command, tmp_path, capsys, monkeypatch):
    make, fragment = READ_CASES[case]
    path = make(tmp_path)
    monkeypatch.chdir(tmp_path)
    before = _files(tmp_path)
    code, output = cli([command, str(path)], capsys)
    assert code == 2, output
    lines = output.strip().splitlines()
    assert lines[0].startswith(f"{path}: "), output
    assert fragment in lines[0], output
    assert "Traceback" not in output
    assert _files(tmp_path) == before


# -- the command line ------------------------------------------------------------------------

@pytest.fixture
def study(tmp_path) -> Path:
    path = tmp_path / "lti-demo.toml"
    path.write_text(tomli_w.dumps(BASE))
    return path


def _read_only_dir(tmp_path: Path) -> Path:
    path = tmp_path / "read-only"
    path.mkdir()
    path.chmod(0o555)
    return path


def _file(tmp_path: Path) -> Path:
    path = tmp_path / "a-file"
    path.write_text("x")
    return path


def _looping_link(tmp_path: Path) -> Path:
    (tmp_path / "loop").symlink_to(tmp_path / "loop")
    return tmp_path / "loop"


def _name_is_file(tmp_path: Path) -> Path:
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "lti-demo").write_text("x")
    return tmp_path / "out"


OUTPUT_CASES = {
    "file": (_file, lambda tmp: tmp / "a-file", "exists and is not a directory"),
    "below-a-file": (lambda tmp: _file(tmp) / "sub", lambda tmp: tmp / "a-file",
                     "exists and is not a directory"),
    "dev-null": (lambda tmp: Path("/dev/null"), lambda tmp: Path("/dev/null"),
                 "exists and is not a directory"),
    "looping-link": (_looping_link, lambda tmp: tmp / "loop", "is a broken or looping link"),
    "read-only": (_read_only_dir, lambda tmp: tmp / "read-only", "directory is not writable"),
    "name-is-a-file": (_name_is_file, lambda tmp: tmp / "out" / "lti-demo",
                       "exists and is not a directory"),
}


@pytest.mark.parametrize("case", sorted(OUTPUT_CASES))
def test_unusable_output_directory(case, study, tmp_path, capsys):
    make, blamed, fragment = OUTPUT_CASES[case]
    output_dir = make(tmp_path)
    before = _files(tmp_path)
    code, output = cli(["run", str(study), "-o", str(output_dir)], capsys)
    assert code == 2, output
    _assert_one_clean_line(output, blamed(tmp_path), "-o", fragment)
    assert _files(tmp_path) == before


@pytest.mark.parametrize("jobs", ["0", "-1", "two", "1.5"])
def test_bad_job_count(jobs, study, tmp_path, capsys):
    code, output = cli(["run", str(study), "-o", str(tmp_path / "out"), "-j", jobs], capsys)
    assert code == 2
    lines = output.strip().splitlines()
    assert len(lines) == 1 and "argument -j/--jobs" in lines[0], output
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("address, fragment", [
    ("tcp://127.0.0.1:1", "cannot reach a Dask scheduler: Timed out trying to connect"),
    ("nonsense", "cannot reach a Dask scheduler: missing port number"),
    ("http://127.0.0.1:8786", "cannot reach a Dask scheduler: unknown address scheme 'http'"),
])
def test_unreachable_scheduler(address, fragment, study, tmp_path, capsys):
    pytest.importorskip("distributed")
    start = time.monotonic()
    code, output = cli(["run", str(study), "-o", str(tmp_path / "out"), "--scheduler", address],
                       capsys)
    assert time.monotonic() - start < 15
    assert code == 2
    _assert_one_clean_line(output, address, "--scheduler", fragment)
    assert not (tmp_path / "out").exists()


def test_scheduler_that_is_not_dask(study, tmp_path, capsys):
    """A server that accepts the connection and never answers is given up on in bounded time."""
    pytest.importorskip("distributed")
    import socket
    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]
    try:
        start = time.monotonic()
        code, output = cli(["run", str(study), "-o", str(tmp_path / "out"), "--scheduler",
                            f"tcp://127.0.0.1:{port}"], capsys)
        assert time.monotonic() - start < 15
    finally:
        server.close()
    assert code == 2
    assert "--scheduler: no Dask scheduler answered within 6 s" in output and "Traceback" not in output


# -- what the runner writes stays inside the results directory --------------------------------

@pytest.mark.parametrize("parts", [("..", "x.json"), ("/elsewhere", "x"), ("runs", "..", ".."),
                                   (".",)])
def test_result_path_refuses_paths_outside(parts, tmp_path):
    with pytest.raises(ValueError, match="outside the results directory"):
        result_path(tmp_path / "out", *parts)


def test_result_path_inside(tmp_path):
    assert result_path(tmp_path, "runs", "a--b--seed0.json") == tmp_path / "runs" / \
        "a--b--seed0.json"


def test_refused_run_leaves_existing_results_untouched(tmp_path, capsys, study):
    """A refused run leaves a pre-existing results directory as it was."""
    out = tmp_path / "out" / "lti-demo"
    out.mkdir(parents=True)
    (out / "keep.txt").write_text("old")
    data = copy.deepcopy(BASE)
    data["run"]["seeds"] = [2**64]
    study.write_text(tomli_w.dumps(data))
    code, _ = cli(["run", str(study), "-o", str(tmp_path / "out")], capsys)
    assert code == 2
    assert [p.name for p in out.iterdir()] == ["keep.txt"]
    assert os.path.getsize(out / "keep.txt") == 3


def test_a_running_scheduler_passes_the_check():
    distributed = pytest.importorskip("distributed")
    from acstudy.cli import _check_scheduler
    with distributed.LocalCluster(n_workers=0, processes=False,
                                  dashboard_address=None) as cluster:
        _check_scheduler(cluster.scheduler_address)


@pytest.mark.slow
def test_a_run_writes_only_inside_its_results_directory(tmp_path, capsys):
    """A complete run (lti plant, two controllers, one seed) touches nothing but
    OUT/<name>/, and the study folder is left as it was."""
    data = copy.deepcopy(BASE)
    for scenario in data["scenarios"].values():
        scenario["duration"] = 20.0
    data["scenarios"].pop("inflow-pulse")
    data["run"] = {"seeds": [0]}
    study_dir = tmp_path / "study"
    study_dir.mkdir()
    path = study_dir / "lti-demo.toml"
    path.write_text(tomli_w.dumps(data))
    before = _files(tmp_path)
    code, output = cli(["run", str(path), "-o", str(tmp_path / "out")], capsys)
    assert code == 0, output
    results = tmp_path / "out" / "lti-demo"
    written = _files(tmp_path) - before - {tmp_path / "out"}
    outside = [p for p in written if not p.is_relative_to(results)]
    assert not outside
    assert results / "runs" / "pid-simc--steps--seed0.json" in written
