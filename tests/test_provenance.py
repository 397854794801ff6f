"""Provenance: cache keys and run hashes follow the code that runs, and only that code.

The code-edit tests copy the core and the built-in plugins into a temporary tree, change one
core function there, and compare the keys a fresh process computes on the original and the
edited tree. The metric-set tests run a small study, change the installed metrics and check
that the runs are not simulated again while the metrics table follows the change.
"""

import ast
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from conftest import FIRST_ORDER, small_study, write_study

import acstudy
import acstudy_control
from acstudy import runner
from acstudy.plugins import load_registry
from acstudy.runner import run_study
from acstudy.study import load_study

ROOT = Path(acstudy.__file__).resolve().parents[1]
PLUGIN_ROOT = Path(acstudy_control.__file__).resolve().parents[1]

# keys of a study with a design model, a synthesized controller and a PID on the LTI plant
KEYS_SCRIPT = """
import json, sys
from pathlib import Path
from acstudy.plugins import load_registry
from acstudy.workspace import Workspace
registry = load_registry()
data = json.loads(sys.argv[1])
ws = Workspace(data, Path(sys.argv[2]), Path(sys.argv[3]), registry)
fp = {f"{kind}:{name}": registry.code_fingerprint(registry.get(kind, name))
      for kind, name in [("plant", "lti"), ("model_builder", "jacobian-grid"),
                         ("controller", "pid"), ("controller", "hinf-lpv"), ("metric", "iae")]}
print(json.dumps({
    "fingerprints": fp, "models": ws.model_keys,
    "runs": {spec.run_id: ws.run_hash(spec) for spec in ws.study.runs},
    "metrics": ws.metrics_hash() if hasattr(ws, "metrics_hash") else None}))
"""


def keyed_study():
    data = small_study()
    data["models"] = {"grid": {"plugin": "jacobian-grid", "params": {
        "scheduling": ["y"], "trim": {"y": [0.0, 1.0, 2]}, "dense": {"y": 2}}}}
    data["controllers"]["slow"] = {"plugin": "hinf-lpv",
                                   "params": {"model": "grid", "synthesis": "grid"}}
    data["run"] = {"seeds": [0]}
    return data


def copy_tree(target: Path) -> Path:
    shutil.copytree(ROOT / "acstudy", target / "acstudy",
                    ignore=shutil.ignore_patterns("__pycache__"))
    for package in ("acstudy_lti", "acstudy_vcc", "acstudy_lpv", "acstudy_control"):
        shutil.copytree(PLUGIN_ROOT / package, target / "plugins" / package,
                        ignore=shutil.ignore_patterns("__pycache__"))
    return target


def edit_function(path: Path, name: str | None) -> None:
    """Add a statement to the body of function ``name`` (default: the first public one)."""
    tree = ast.parse(path.read_text())
    function = next(node for node in tree.body if isinstance(node, ast.FunctionDef)
                    and (node.name == name if name else not node.name.startswith("_")))
    first = function.body[0]
    lines = path.read_text().splitlines(keepends=True)
    lines.insert(first.end_lineno if ast.get_docstring(function) else first.lineno - 1,
                 " " * first.col_offset + "_edited = True\n")
    path.write_text("".join(lines))


EDITS = {
    "baseline": None,
    "synthesis": ("acstudy/synthesis/design.py", None),
    "hulls": ("acstudy/lpv/hulls.py", None),
    "simulate": ("acstudy/simulate.py", "simulate"),
    "metrics": ("acstudy/metrics.py", "_integral"),
}


@pytest.fixture(scope="module")
def keys(tmp_path_factory):
    """Keys computed by a fresh process on the original tree and on each edited copy."""
    base = tmp_path_factory.mktemp("provenance")
    study = write_study(base / "study.toml", keyed_study())
    data = json.dumps(keyed_study())
    processes = {}
    for label, edit in EDITS.items():
        tree = copy_tree(base / label)
        if edit is not None:
            path, function = edit
            edit_function(tree / path, function)
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tree), str(tree / "plugins")]))
        processes[label] = subprocess.Popen(
            [sys.executable, "-c", KEYS_SCRIPT, data, str(study), str(base / "out")],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=base)
    found = {}
    for label, process in processes.items():
        out, err = process.communicate(timeout=300)
        assert process.returncode == 0, err
        found[label] = json.loads(out)
    return found


def _changed(keys, label, group):
    before, after = keys["baseline"][group], keys[label][group]
    return {name for name in before if before[name] != after[name]}


NESTED_IMPORTS = """
import a
if x:
    from . import b
else:
    import c.d as e
try:
    import f
except ImportError:
    from g import h
else:
    import i
finally:
    import j
class K:
    def m(self):
        with open(p) as handle:
            for q in r:
                while s:
                    import t
        match u:
            case 1:
                from v import w
        return lambda: __import__("not_a_statement")
async def n():
    async with z:
        import y
"""


def test_the_import_scan_finds_each_import_statement_as_ast_walk_does():
    """The fingerprint's scan visits statements only: on a module with imports in every kind
    of block, and on every module of the core, the plugins and the tests, it finds the import
    statements ast.walk finds (the reference: every node of the tree)."""
    from acstudy.provenance import _statements

    def imports(nodes):
        return sorted(ast.dump(n) for n in nodes if isinstance(n, (ast.Import, ast.ImportFrom)))
    tree = ast.parse(NESTED_IMPORTS)
    assert len(imports(ast.walk(tree))) == 10
    assert imports(_statements(tree.body)) == imports(ast.walk(tree))
    for path in [*ROOT.joinpath("acstudy").rglob("*.py"), *PLUGIN_ROOT.rglob("*.py"),
                 *Path(__file__).parent.glob("*.py")]:
        tree = ast.parse(path.read_bytes())
        assert imports(_statements(tree.body)) == imports(ast.walk(tree)), path


FINGERPRINT_SCRIPT = """
import json, sys
from acstudy.plugins import load_registry
from acstudy.provenance import fingerprint, module_closure
packages = sorted(load_registry().packages())
roots = ["acstudy.runner", "acstudy_control.hinf_lpv", "acstudy_vcc.plant"]
print(json.dumps([module_closure(roots, packages), fingerprint(roots, packages)]))
"""


def test_the_stored_import_scans_give_the_parsed_fingerprints(tmp_path):
    """The import scans kept in the user cache: fresh processes give the same closure and
    fingerprint with an empty cache (parsed, then stored), a filled one (read), damaged entries
    (parsed again) and a cache that cannot be written (a file where its folder goes)."""
    def run(cache: Path):
        env = {**os.environ, "ACSTUDY_CACHE_DIR": str(cache)}
        out = subprocess.run([sys.executable, "-c", FINGERPRINT_SCRIPT], env=env, check=True,
                             capture_output=True, text=True).stdout
        return json.loads(out)
    cache = tmp_path / "cache"
    parsed = run(cache)
    stored = sorted((cache / "imports").glob("*.json"))
    assert stored and "acstudy.runner" in parsed[0] and "acstudy_vcc.trim" in parsed[0]
    assert run(cache) == parsed
    for entry, damage in zip(stored, ["{not json", '{"a": 1}', "[1, 2]"] * len(stored)):
        entry.write_text(damage)
    assert run(cache) == parsed
    assert all(isinstance(json.loads(entry.read_text()), list) for entry in stored)  # again
    blocked = tmp_path / "blocked"
    blocked.mkdir()
    (blocked / "imports").write_text("a file, not a folder")
    assert run(blocked) == parsed


def test_edit_in_synthesis_invalidates_the_synthesized_design_only(keys):
    assert _changed(keys, "synthesis", "fingerprints") == {"controller:hinf-lpv"}
    assert _changed(keys, "synthesis", "models") == set()
    assert _changed(keys, "synthesis", "runs") == {"slow--step--seed0"}
    assert keys["synthesis"]["metrics"] == keys["baseline"]["metrics"]


def test_edit_in_lpv_hulls_invalidates_the_model_and_its_users(keys):
    assert _changed(keys, "hulls", "fingerprints") == {"model_builder:jacobian-grid",
                                                       "controller:hinf-lpv"}
    assert _changed(keys, "hulls", "models") == {"grid"}
    assert _changed(keys, "hulls", "runs") == {"slow--step--seed0"}


def test_edit_in_simulate_invalidates_every_run_but_no_design(keys):
    assert _changed(keys, "simulate", "runs") == {"pi--step--seed0", "slow--step--seed0"}
    assert _changed(keys, "simulate", "models") == set()
    assert not {"controller:pid", "controller:hinf-lpv", "plant:lti",
                "model_builder:jacobian-grid"} & _changed(keys, "simulate", "fingerprints")


def test_edit_in_metrics_recomputes_metrics_without_simulating(keys):
    assert keys["metrics"]["metrics"] is not None
    assert keys["metrics"]["metrics"] != keys["baseline"]["metrics"]
    assert _changed(keys, "metrics", "runs") == set()
    assert _changed(keys, "metrics", "models") == set()
    assert _changed(keys, "metrics", "fingerprints") == {"metric:iae"}


FINAL_ERROR = """
    import numpy as np
    from pydantic import BaseModel
    from acstudy import hookimpl
    from acstudy.metrics import MetricValue

    class Params(BaseModel):
        scale: float = 1.0

    def final_error(params):
        def metric(run):
            return [MetricValue("final_error", name, "", params.scale * abs(
                run.column("reference", name)[-1] - run.column("output", name)[-1]))
                for name in run.tracked]
        return metric

    @hookimpl
    def acstudy_register_metrics(register):
        register("final_error", final_error, params=Params)
"""


@pytest.fixture
def extra_metric(tmp_path, monkeypatch):
    """A registry with a third-party metric, and the plain one; returns a switch."""
    (tmp_path / "final_error_plugin.py").write_text(textwrap.dedent(FINAL_ERROR))
    monkeypatch.syspath_prepend(str(tmp_path))
    import final_error_plugin
    with_metric = load_registry(extra=(("final-error", final_error_plugin),))
    plain = load_registry()

    def install(installed: bool) -> None:
        monkeypatch.setattr(runner, "default_registry",
                            lambda: with_metric if installed else plain)
    return install


def _trace_stamps(directory: Path) -> dict[str, int]:
    return {p.name: p.stat().st_mtime_ns for p in sorted((directory / "traces").glob("*"))}


def test_installing_a_metric_plugin_recomputes_metrics_from_stored_traces(tmp_path,
                                                                         extra_metric):
    study = write_study(tmp_path / "small.toml", small_study())
    out = tmp_path / "results"
    extra_metric(False)
    assert run_study(study, out) == 0
    stamps = _trace_stamps(out / "small")
    assert len(stamps) == 4

    extra_metric(True)
    assert run_study(study, out) == 0
    assert _trace_stamps(out / "small") == stamps  # nothing simulated again
    metrics = pd.read_parquet(out / "small" / "metrics.parquet")
    final = metrics[metrics.metric == "final_error"].set_index("run_id")["value"]
    assert len(final) == 4
    for run_id, value in final.items():  # independent of the metric: read the trace file
        trace = pq.read_table(out / "small" / "traces" / f"{run_id}.parquet").to_pandas()
        expected = abs(trace["reference/y"].iloc[-1] - trace["output/y"].iloc[-1])
        assert value == pytest.approx(expected, rel=1e-12)
    iae = metrics[metrics.metric == "IAE"].set_index("run_id")["value"]
    assert np.isfinite(iae).all() and len(iae) == 4

    extra_metric(False)  # removing it again
    assert run_study(study, out) == 0
    assert _trace_stamps(out / "small") == stamps
    metrics = pd.read_parquet(out / "small" / "metrics.parquet")
    assert "final_error" not in set(metrics.metric)
    assert metrics[metrics.metric == "IAE"].set_index("run_id")["value"].equals(iae)


def test_a_changed_metric_table_recomputes_only_the_metrics(tmp_path):
    data = small_study(metrics={"settling_time": {"band_fraction": 0.02}})
    study = write_study(tmp_path / "small.toml", data)
    out = tmp_path / "results"
    assert run_study(study, out) == 0
    stamps = _trace_stamps(out / "small")
    first = pd.read_parquet(out / "small" / "metrics.parquet")

    write_study(study, small_study(metrics={"settling_time": {"band_fraction": 0.2}}))
    assert run_study(study, out) == 0
    assert _trace_stamps(out / "small") == stamps
    second = pd.read_parquet(out / "small" / "metrics.parquet")
    before = first[first.metric == "settling_time"].set_index("run_id")["value"]
    after = second[second.metric == "settling_time"].set_index("run_id")["value"]
    assert (after <= before).all() and (after < before).any()  # a wider band settles sooner

    changed = small_study(metrics={"settling_time": {"band_fraction": 0.2}})
    changed["plant"] = dict(FIRST_ORDER, params={**FIRST_ORDER["params"], "A": [[-0.4]]})
    write_study(study, changed)
    assert run_study(study, out) == 0
    assert all(_trace_stamps(out / "small")[name] != stamp for name, stamp in stamps.items())


COUNTING_PLANT = """
    from acstudy import hookimpl
    from acstudy_lti.plant import LtiParams, LtiPlant, lti_signals

    BUILT = []

    class CountingPlant(LtiPlant):
        def __init__(self, params):
            BUILT.append(params)
            super().__init__(params)

    @hookimpl
    def acstudy_register_plants(register):
        register("counting-lti", CountingPlant, params=LtiParams, signals=lti_signals)
"""


def _output_stamps(directory: Path) -> dict[Path, int]:
    """Recording, report, figures, model parts and traces -> modification time."""
    return {p: p.stat().st_mtime_ns for p in directory.rglob("*")
            if p.suffix in (".rrd", ".md", ".png") or p.parent.name == "traces"}


def test_plant_built_once_and_a_complete_rerun_rewrites_nothing(tmp_path, monkeypatch):
    (tmp_path / "counting_plant.py").write_text(textwrap.dedent(COUNTING_PLANT))
    monkeypatch.syspath_prepend(str(tmp_path))
    import counting_plant
    registry = load_registry(extra=(("counting", counting_plant),))
    monkeypatch.setattr(runner, "default_registry", lambda: registry)
    data = small_study(plant=dict(FIRST_ORDER, plugin="counting-lti"))
    study = write_study(tmp_path / "small.toml", data)
    load_study(study, registry)  # validation checks signal names without building the plant
    assert counting_plant.BUILT == []

    out = tmp_path / "results"
    assert run_study(study, out) == 0
    assert len(counting_plant.BUILT) == 1  # validation, designs and 4 inline runs: one plant
    written = _output_stamps(out / "small")
    assert any(p.suffix == ".rrd" for p in written) and any(p.suffix == ".png" for p in written)

    assert run_study(study, out) == 0  # every run complete: no plant, no file rewritten
    assert len(counting_plant.BUILT) == 1
    assert _output_stamps(out / "small") == written
    report = out / "small" / "report.md"
    assert report.stat().st_mtime_ns == written[report]

    write_study(study, {**data, "metrics": {"iae": {}}})  # new metric set: a new report
    assert run_study(study, out) == 0
    assert len(counting_plant.BUILT) == 1
    assert report.stat().st_mtime_ns != written[report]
    assert "ITAE" not in report.read_text() and "IAE" in report.read_text()
