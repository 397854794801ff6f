"""The tutorial notebook (docs/tutorial.py, a jupytext percent script) executed in a Jupyter
kernel: every cell runs, its figures render, and its numbers agree with closed forms computed
here from the plant it declares. And Results.controller: a controller rebuilt from a results
directory's design cache is the one its runs used, and is never designed again."""

import base64
import io
import json
import shutil
from pathlib import Path

import control
import jupytext
import nbclient
import nbformat
import numpy as np
import pytest
from matplotlib.image import imread
from scipy.linalg import expm

import acstudy

ROOT = Path(__file__).resolve().parents[1]
TUTORIAL = ROOT / "docs" / "tutorial.py"

#: run in the kernel after the tutorial: what the checks below need, as JSON on stdout
PROBE = """
import json as _json
def _figure(figure):
    figure.canvas.draw()
    return {"lines": [[len(line.get_xdata()) for line in ax.lines] for ax in figure.axes],
            "finite": [bool(np.isfinite(line.get_ydata()).any()) for ax in figure.axes
                       for line in ax.lines]}
print(_json.dumps({
    "tank": tank, "omega": omega, "dc_gain": np.asarray(dc_gain).tolist(),
    "magnitude": magnitude, "J_tank": J_tank.to_dict(),
    "J_ac": ac_results.metrics.query("metric == 'J'").set_index("run_id")["value"].to_dict(),
    "baseline_ac": ac_results.runs.set_index("run_id")["controller"].to_dict(),
    "frozen": {k: np.asarray(getattr(frozen, k)).tolist() for k in "ABCD"},
    "frozen_dt": frozen.dt, "frozen_inputs": frozen.input_labels,
    "frozen_outputs": frozen.output_labels,
    "spectral_radius": float(np.max(np.abs(loop_poles))),
    "figures": {name: _figure(globals()[name])
                for name in ("steps_figure", "inputs_figure", "ac_figure")},
}))
"""


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
    """The tutorial as a notebook, executed in a fresh directory (its results/ go there), and
    what the probe cell printed."""
    notebook = jupytext.read(TUTORIAL)
    notebook.cells.append(nbformat.v4.new_code_cell(PROBE))
    workdir = tmp_path_factory.mktemp("tutorial")
    nbclient.NotebookClient(notebook, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(workdir)}}).execute()
    probe = "".join(o.get("text", "") for o in notebook.cells[-1].outputs
                    if o.output_type == "stream" and o.name == "stdout")
    return notebook, json.loads(probe)


def test_every_cell_runs_without_an_error(executed):
    notebook, _ = executed
    code = [cell for cell in notebook.cells if cell.cell_type == "code"]
    errors = [o for cell in code for o in cell.outputs if o.output_type == "error"]
    assert errors == []
    assert all(cell.execution_count for cell in code)


def test_the_figures_render_with_their_traces_drawn(executed):
    notebook, probe = executed
    # in the kernel: every panel has lines, each over the whole run (600 s at 0.5 s; 90 s at
    # 0.1 s), one per run at least, with finite values
    figures = probe["figures"]
    assert len(figures["steps_figure"]["lines"]) == 2  # y1, y2
    assert len(figures["ac_figure"]["lines"]) == 4  # pe, SH, Nc, alpha
    for name, samples in (("steps_figure", 1201), ("inputs_figure", 1201), ("ac_figure", 901)):
        for panel in figures[name]["lines"]:
            assert panel and set(panel) == {samples}
        assert all(figures[name]["finite"])
    # in the notebook: each figure displayed as a PNG that is not blank
    images = [o.data["image/png"] for cell in notebook.cells if cell.cell_type == "code"
              for o in cell.outputs if "image/png" in o.get("data", {})]
    assert len(images) == 3
    for encoded in images:
        pixels = imread(io.BytesIO(base64.b64decode(encoded)), format="png")[..., :3]
        inked = np.mean(np.any(pixels < 0.9, axis=-1))
        assert 0.02 < inked < 0.6  # lines, labels and grid drawn on a white figure


def test_the_baselines_j_is_one_and_j_is_per_controller(executed):
    _, probe = executed
    J = probe["J_tank"]  # scenario -> controller -> J
    assert set(J) == {"steps", "inflow-pulse"}
    for scenario in J.values():
        assert set(scenario) == {"pid-simc", "pid-fast", "hinf"}
        assert scenario["pid-simc"] == pytest.approx(1.0, abs=1e-12)
        assert scenario["pid-fast"] != pytest.approx(1.0, abs=1e-3)
    baseline = [run for run, controller in probe["baseline_ac"].items() if controller == "pid"]
    assert [probe["J_ac"][run] for run in baseline] == pytest.approx([1.0], abs=1e-12)


def test_the_dc_gain_and_frequency_response_are_the_declared_plants(executed):
    _, probe = executed
    A, B, C, D = (np.array(probe["tank"][k]) for k in "ABCD")
    assert probe["dc_gain"] == pytest.approx(-C @ np.linalg.solve(A, B) + D, rel=1e-12)
    w = probe["omega"]
    G = C @ np.linalg.solve(1j * w * np.eye(len(A)) - A, B) + D
    assert probe["magnitude"] == pytest.approx(abs(G[0, 0]), rel=1e-10)


def test_the_frozen_design_closes_a_stable_loop_on_the_sampled_tank(executed):
    _, probe = executed
    h = probe["frozen_dt"]
    assert h == 0.5  # the scenarios' sample time, s
    assert probe["frozen_inputs"] == ["e_y1", "e_y2"] and probe["frozen_outputs"] == ["v1", "v2"]
    A, B, C = (np.array(probe["tank"][k]) for k in "ABC")
    n, m = B.shape
    # the tank under a zero-order hold: [Ad Bd] from the matrix exponential of [[A B], [0 0]]
    block = expm(np.block([[A, B], [np.zeros((m, n + m))]]) * h)
    Ad, Bd = block[:n, :n], block[:n, n:]
    Ak, Bk, Ck, Dk = (np.array(probe["frozen"][k]) for k in "ABCD")
    assert np.allclose(Dk, 0)  # integral action: the command waits one sample
    # x+ = Ad x + Bd Ck xk, xk+ = Ak xk + Bk (r - C x)
    loop = np.block([[Ad, Bd @ Ck], [-Bk @ C, Ak]])
    radius = np.max(np.abs(np.linalg.eigvals(loop)))
    assert radius < 1
    assert probe["spectral_radius"] == pytest.approx(radius, rel=1e-6)


# -- Results.controller --------------------------------------------------------------------
# lti-demo's tank with an H-inf design on a 2 x 2 grid of levels 0.5-1.5 V, run on constant
# references at 0 with an inflow pulse: the measured levels stay below 0.5 V, so the run-time
# controller is scheduled at the grid's corner (0.5, 0.5) throughout (clipped to the box) and
# is the LTI controller frozen there (the tank being linear, every grid point's design is the
# same: what this checks is that the cached design is the one the run used)
CORNER = {"y1": 0.5, "y2": 0.5}


def corner_study():
    import tomllib
    data = tomllib.loads((ROOT / "studies" / "lti-demo.toml").read_text())
    data["name"] = "corner"
    data["models"] = {"grid": {"plugin": "jacobian-grid", "params": {
        "scheduling": ["y1", "y2"], "trim": {"y1": [0.5, 1.5, 2], "y2": [0.5, 1.5, 2]}}}}
    data["controllers"] = {
        "pid-simc": data["controllers"]["pid-simc"],
        "hinf": {"plugin": "hinf-lpv", "params": {
            "model": "grid", "synthesis": "grid", "disturbances": ["q1", "q2"],
            "error_gain": [1.0], "error_pole": [0.01], "control_weight": [0.5],
            "noise": [0.02], "pole_limit": 0.0, "integral_action": True}}}
    pulse = data["scenarios"]["inflow-pulse"]
    data["scenarios"] = {"inflow-pulse": {**pulse, "duration": 150.0}}
    data["run"] = {"seeds": [0]}
    return data


@pytest.fixture(scope="module")
def corner(tmp_path_factory):
    return acstudy.run(corner_study(), out=tmp_path_factory.mktemp("corner"))


def test_the_rebuilt_controller_frozen_at_a_grid_point_gives_the_runs_commands(corner):
    trace = corner.trace("hinf--inflow-pulse--seed0")
    measured = trace[["measurement/y1", "measurement/y2"]].to_numpy()
    assert measured.max() < 0.5  # the premise: scheduled at the corner all along
    commands = trace[["command/v1", "command/v2"]].to_numpy()
    inputs = trace[["input/v1", "input/v2"]].to_numpy()
    assert np.array_equal(commands, inputs)  # and never limited by the pumps' range
    K = corner.controller("hinf", "inflow-pulse").to_statespace(CORNER)
    errors = trace[["reference/y1", "reference/y2"]].to_numpy() - measured
    # the frozen controller from rest, driven by the run's errors (python-control's own
    # simulation): the command's deviations from the trimmed inputs the run started from
    response = control.forced_response(K, U=errors.T, X0=np.zeros(K.nstates))
    assert np.abs(commands - commands[0]).max() > 0.1  # the pulse moved the pumps
    assert response.outputs.T == pytest.approx(commands - commands[0], abs=1e-9)


def test_a_missing_design_is_an_error_and_is_not_designed_again(corner, tmp_path):
    copy = tmp_path / "corner"
    shutil.copytree(corner.directory, copy)
    designs = sorted((copy / "cache" / "controllers").glob("hinf-*.npz"))
    assert len(designs) == 1
    designs[0].unlink()
    copied = acstudy.load(copy)
    with pytest.raises(acstudy.ResultError, match="no cached design of controller 'hinf'"):
        copied.controller("hinf", "inflow-pulse")
    assert list((copy / "cache" / "controllers").glob("hinf-*.npz")) == []
    for model in (copy / "cache" / "models").iterdir():
        shutil.rmtree(model)
    with pytest.raises(acstudy.ResultError, match="design model 'grid' .* is not cached"):
        copied.controller("hinf", "inflow-pulse")
    assert list((copy / "cache" / "models").iterdir()) == []
    with pytest.raises(KeyError, match="hinf"):
        copied.controller("hinf-lpv", "inflow-pulse")


def test_a_cached_design_other_than_the_runs_is_an_error(corner, tmp_path):
    copy = tmp_path / "corner"
    shutil.copytree(corner.directory, copy)
    manifest = json.loads((copy / "manifest.json").read_text())
    run = next(r for r in manifest["runs"] if r["controller"] == "hinf")
    assert run["design_digest"] == corner.controller("hinf", "inflow-pulse").design_digest()
    run["design_digest"] = "0" * len(run["design_digest"])  # as if another design ran
    (copy / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(acstudy.ResultError, match="not the one its runs recorded"):
        acstudy.load(copy).controller("hinf", "inflow-pulse")
