"""switched-lpv's run-time parts: the subset chain and its surfaces, the selector's hysteresis and
dwell time, the reset map at a switch (w-plane controller state continuous; output continuous
when the two subsets' controllers agree), and the partition it publishes as the report draws it."""

from __future__ import annotations

import numpy as np
import pytest
from acstudy_control.bank import ControllerBank
from acstudy_control.switching import HysteresisSelector, SubsetChain
from acstudy_control.weights import w_plane

from acstudy import BuildContext, ControllerContext
from acstudy.plugins import default_registry

BOX = {"pe": (180e3, 220e3), "SH": (2.0, 15.0)}
H = 0.1  # s
REGISTRY = default_registry()


def chain(hysteresis=1.0, subsets=({"SH": (2.0, 9.0)}, {"SH": (8.0, 15.0)})):
    return SubsetChain(BOX, list(subsets), hysteresis)


def test_chain_surfaces_sit_in_the_overlap_by_the_hysteresis():
    c = chain(1.0)
    assert c.signal == "SH" and c.up[0] == 9.0 and c.down[1] == 8.0
    c = chain(0.5)
    assert c.up[0] == pytest.approx(8.75) and c.down[1] == pytest.approx(8.25)
    c = chain(0.0)
    assert c.up[0] == c.down[1] == pytest.approx(8.5)
    surfaces = chain(1.0).surfaces()
    assert [(s, t) for s, t, _, _ in surfaces] == [(0, 1), (1, 0)]
    _, _, lo, hi = surfaces[0]
    assert list(lo) == [180e3, 9.0] and list(hi) == [220e3, 9.0]


@pytest.mark.parametrize("subsets, message", [
    (({"SH": (2.0, 8.0)}, {"SH": (9.0, 15.0)}), "must overlap"),
    (({"SH": (3.0, 9.0)}, {"SH": (8.0, 15.0)}), "must cover"),
    (({"SH": (2.0, 9.0), "pe": (180e3, 200e3)}, {"SH": (8.0, 15.0)}), "one scheduling signal"),
    (({"Tx": (2.0, 9.0)}, {"SH": (8.0, 15.0)}), "not scheduling signals"),
    (({"SH": (2.0, 9.0)}, {"SH": (5.0, 12.0)}, {"SH": (8.0, 15.0)}), "only neighbours"),
])
def test_bad_subsets_are_refused(subsets, message):
    with pytest.raises(ValueError, match=message):
        chain(1.0, subsets)


def test_selector_hysteresis():
    s = HysteresisSelector(chain(1.0), dwell_steps=0)
    assert s.reset(np.array([200e3, 8.5])) == 0      # in both switching intervals: the lower
    path = [8.9, 9.0, 9.1, 8.5, 8.1, 8.0, 7.9, 8.5, 9.05]
    active = [s.update(np.array([200e3, v])) for v in path]
    assert active == [0, 0, 1, 1, 1, 1, 0, 0, 1]


def test_selector_dwell_time_holds_the_active_subset():
    s = HysteresisSelector(chain(0.0), dwell_steps=3)   # one surface at 8.5 both ways
    s.reset(np.array([200e3, 8.0]))
    active, switches = [], []
    for v in [8.6, 8.4, 8.4, 8.4, 8.6, 8.6, 8.6, 8.6]:
        active.append(s.update(np.array([200e3, v])))
        switches.append(s.switch)
    # up at once (the start counts as settled), then 3 samples before each further switch
    assert active == [1, 1, 1, 0, 0, 0, 1, 1]
    assert switches == [1, 0, 0, -1, 0, 0, 1, 0]


def _controller(rng, n=3, m=2, q=2):
    A = rng.standard_normal((n, n)) - 2 * np.eye(n)
    return (A, rng.standard_normal((n, m)), rng.standard_normal((q, n)),
            rng.standard_normal((q, m)))


def test_bank_continuous_state_gives_the_continuous_controller_output():
    # one controller: the bank's discrete output equals C x_c + D e of the continuous
    # controller, with x_c the continuous state the bank reports
    rng = np.random.default_rng(0)
    K = _controller(rng)
    bank = ControllerBank([K], H)
    w = np.ones(1)
    for _ in range(20):
        e = rng.standard_normal(2)
        xc = bank.continuous_state(w, e)
        assert bank.step(w, e) == pytest.approx(K[2] @ xc + K[3] @ e, rel=1e-10, abs=1e-12)
    other = ControllerBank([_controller(rng)], H)
    e = rng.standard_normal(2)
    other.set_continuous_state(w, e, xc)
    assert other.continuous_state(w, e) == pytest.approx(xc, rel=1e-10, abs=1e-12)


def _component(kind, name, values):
    c = REGISTRY.get(kind, name)
    return c, c.params.model_validate(values)


def _plant():
    """dx/dt = -x + v (x in K, 2 states); outputs y0 = x0, y1 = x1 (tracked), pe = 1e5 x0 and
    SH = x1 (scheduling): an equilibrium at every point of the box."""
    state = [{"name": "x0", "unit": "K"}, {"name": "x1", "unit": "K"}]
    c, params = _component("plant", "lti", {
        "A": [[-1.0, 0.0], [0.0, -1.0]], "B": [[1.0, 0.0], [0.0, 1.0]],
        "C": [[1.0, 0.0], [0.0, 1.0], [1e5, 0.0], [0.0, 1.0]], "D": [[0.0, 0.0]] * 4,
        "states": state, "inputs": [{"name": "v0", "unit": "K"}, {"name": "v1", "unit": "K"}],
        "outputs": [{"name": "y0", "unit": "K"}, {"name": "y1", "unit": "K"},
                    {"name": "pe", "unit": "Pa"}, {"name": "SH", "unit": "K"}]})
    return c.factory(params)


def _switched(controllers, subsets=({"SH": (2.0, 9.0)}, {"SH": (8.0, 15.0)}), hysteresis=1.0):
    """switched-lpv from its registered factory on a 2 x 2 design grid per subset, the
    design's w-plane controllers ``controllers`` (per subset, in the grid's point order)
    standing for the synthesis' through the design cache; measurements [y0, y1, pe, SH], unit
    scales, no filters, no integral action and no dwell time (u - u0 is the active bank's
    output). Returns the controller and the trimmed point at pe = 200 kPa, SH = 8.5 K."""
    plant = _plant()
    builder, grid_params = _component("model_builder", "jacobian-grid", {
        "scheduling": ["pe", "SH"], "trim": {"pe": [180e3, 220e3, 2], "SH": [2.0, 15.0, 2]},
        "dense": {"pe": 2, "SH": 2}})
    grid = builder.factory(grid_params).build(BuildContext(plant, {}))
    flat = [K for ks in controllers for K in ks]
    matrices = {"sizes": np.array([len(ks) for ks in controllers]),
                **{name: np.stack([K[k] for K in flat]) for k, name in enumerate(
                    ("AK", "BK", "CK", "DK"))},
                "gamma": np.array(1.0), "gamma_opt": np.array(1.0),
                "worst_norm": np.array(1.0), "subset_norms": np.ones(len(controllers)),
                "surface_margin": np.array(0.0)}
    c, params = _component("controller", "switched-lpv", {
        "model": "grid", "subsets": [dict(s) for s in subsets], "hysteresis": hysteresis,
        "design_points": {"pe": 2, "SH": 2}, "lyapunov": "constant", "disturbances": [],
        "integral_action": False, "dwell_time": 0.0})
    point = plant.trim({"pe": 200e3, "SH": 8.5})
    context = ControllerContext(plant=plant, signals=plant.signals, tracked=("y0", "y1"),
                                models={"grid": grid}, sample_time=H, point=point,
                                design_cache=lambda build: matrices)
    return c.factory(params, context), point


def _random_subsets(rng, count):
    return [[_controller(rng) for _ in range(4)] for _ in range(count)]


@pytest.mark.parametrize("identical", [True, False])
def test_reset_map_at_a_switch(identical):
    rng = np.random.default_rng(1)
    if identical:   # one controller everywhere: both subsets' blends agree at every point
        K = _controller(rng)
        lower, upper = [K] * 4, [K] * 4
    else:
        lower, upper = [_controller(rng) for _ in range(4)], [_controller(rng) for _ in range(4)]
    ctl, point = _switched([lower, upper])
    banks = ctl.banks
    reference = ControllerBank(lower, H)         # the lower subset's bank, never switched
    ctl.reset(point)
    outputs, unswitched, modes = [], [], []
    for sh in [8.5, 8.8, 9.2, 9.5]:
        p, e = [200e3, sh], rng.standard_normal(2)
        old = ctl.active
        xc = banks[old].bank.continuous_state(banks[old].weights_at(p), e)
        outputs.append(ctl.step(0.0, np.array([0.0, 0.0, *p]), e) - point.inputs)
        unswitched.append(reference.step(banks[0].weights_at(p), e))
        modes.append(ctl.internals()[:2].tolist())
        if ctl.active != old:
            assert (old, ctl.active, sh) == (0, 1, 9.2)
            # the new subset's w-plane controller (the exact inverse of its Tustin blend),
            # started from the old one's w-plane state: its output is C x_c + D e
            _, _, C, D = w_plane(*banks[1].bank.blend(banks[1].weights_at(p)), H)
            np.testing.assert_allclose(outputs[-1], C @ xc + D @ e, rtol=1e-9, atol=1e-12)
    assert ctl.active == 1
    assert modes == [[1.0, 0.0], [1.0, 0.0], [2.0, 1.0], [2.0, 0.0]]
    if identical:   # no jump: the switched run equals the unswitched bank's
        np.testing.assert_allclose(outputs, unswitched, rtol=1e-9, atol=1e-12)
    else:
        assert not np.allclose(outputs[2:], unswitched[2:])


def test_report_draws_the_mode_sequence_with_the_switches_on_the_outputs():
    from acstudy.display import DisplayUnit
    from acstudy.figures_modes import mode_figure
    from acstudy.stored import Trace
    t = np.arange(6) * 1.0
    sh = np.array([8.0, 8.5, 9.2, 9.5, 8.4, 7.9])
    mode = np.array([1, 1, 2, 2, 2, 1.0])
    run = {"run_id": "s", "controller": "switched", "scenario": "x", "seed": 0, "status": "ok"}
    switched = Trace(run, t, {"output/SH": sh, "internal/mode": mode}, {})
    plain = Trace({**run, "controller": "pid"}, t, {"output/SH": sh}, {})
    manifest = {"controllers": {"switched": {}, "pid": {}}}
    units = {"output/SH": DisplayUnit("K")}
    assert mode_figure(manifest, "x", [plain], ["SH"], units) is None
    fig = mode_figure(manifest, "x", [switched, plain], ["SH"], units)
    top, output = fig.axes[:2]
    np.testing.assert_array_equal(top.lines[0].get_ydata(), mode)
    dots = [line for line in output.lines if line.get_marker() == "o"][0]
    np.testing.assert_array_equal(dots.get_xdata(), [2.0, 5.0])   # the two switches
    np.testing.assert_array_equal(dots.get_ydata(), [9.2, 7.9])



def test_partition_names_the_subsets_and_the_hysteresis_thresholds():
    from acstudy import SwitchingController
    subsets = ({"SH": (2.0, 7.0)}, {"SH": (6.0, 11.0)}, {"SH": (10.0, 15.0)})
    ctl, point = _switched(_random_subsets(np.random.default_rng(2), 3), subsets,
                           hysteresis=0.5)
    assert isinstance(ctl, SwitchingController)
    partition = ctl.switching_partition()
    assert [box["SH"] for box in partition.modes] == [(2.0, 7.0), (6.0, 11.0), (10.0, 15.0)]
    assert all(box["pe"] == BOX["pe"] for box in partition.modes)
    # half of each 1 K overlap between the surfaces: up at 6.75 / 10.75, down at 6.25 / 10.25
    assert [(t.source, t.target, t.value) for t in partition.thresholds] == [
        (1, 2, 6.75), (2, 1, 6.25), (2, 3, 10.75), (3, 2, 10.25)]
    assert partition.column("SH") == "internal/schedule_SH"
    assert partition.column("pe") == "output/pe"
    assert partition.switching_signals == ("SH",)
    # the controller switches where its partition says it does
    ctl.reset(point)
    path = [10.7, 10.8, 10.3, 10.2, 6.3, 6.2, 6.7, 6.8]
    modes = []
    for sh in path:
        ctl.step(0.0, np.array([0.0, 0.0, 200e3, sh]), np.zeros(2))
        modes.append(int(ctl.internals()[0]))
    assert ctl.internals()[2] == sh   # the scheduling value the partition's column names
    assert modes == [2, 3, 3, 2, 2, 1, 1, 2]


@pytest.mark.parametrize("record, message", [
    ({"modes": []}, "at least one mode"),
    ({"modes": [{"SH": [2, 9]}, {"pe": [1, 2]}]}, "same scheduling signals"),
    ({"modes": [{"SH": [9, 2]}]}, "increasing"),
    ({"modes": [{"SH": [2, 9]}, {"SH": [8, 15]}],
      "thresholds": [{"source": 1, "target": 3, "signal": "SH", "value": 9}]}, "two different"),
    ({"modes": [{"SH": [2, 9]}, {"SH": [8, 15]}],
      "thresholds": [{"source": 1, "target": 2, "signal": "pe", "value": 9}]}, "scheduling signal"),
    ({"modes": [{"SH": [2, 9]}], "schedule": {"pe": "internal/x"}}, "no mode bounds"),
    ({"thresholds": []}, "malformed"),
])
def test_bad_partitions_are_refused(record, message):
    from acstudy import SwitchingPartition
    with pytest.raises(ValueError, match=message):
        SwitchingPartition.from_record(record)


def test_report_draws_the_switching_sequence_on_the_partition():
    from acstudy.display import DisplayUnit
    from acstudy.figures_modes import MODE_COLORS, partition_figure
    from acstudy.stored import Trace
    from matplotlib.colors import to_rgb
    ctl, _ = _switched(_random_subsets(np.random.default_rng(3), 2))   # up at 9 K, down at 8 K
    partition = ctl.switching_partition()
    t = np.arange(8) * 1.0
    sh = np.array([7.0, 8.5, 9.3, 10.0, 8.6, 7.9, 7.5, 7.0])   # the selector's view
    mode = np.array([1, 1, 2, 2, 2, 1, 1, 1.0])
    pe = np.linspace(200e3, 215e3, 8)
    run = {"run_id": "s", "controller": "switched", "scenario": "x", "seed": 0, "status": "ok",
           "partition": partition.to_record()}
    trace = Trace(run, t, {"internal/mode": mode, "internal/schedule_SH": sh,
                           "output/pe": pe, "output/SH": sh + 0.1}, {})
    units = {"internal/schedule_SH": DisplayUnit("K"), "output/pe": DisplayUnit("kPa", 1e-3),
             "output/SH": DisplayUnit("K")}
    from acstudy.figures_modes import partitioned_runs
    manifest = {"controllers": {"switched": {}}}
    # drawn only for runs that record a partition and log its scheduling column
    bare = Trace(run, t, {"internal/mode": mode, "output/pe": pe, "output/SH": sh}, {})
    plain = Trace({**run, "partition": None}, t, trace.columns, {})
    assert partitioned_runs(manifest, [bare, plain]) == {}
    assert partitioned_runs(manifest, [bare, trace]) == {"switched": trace}
    fig = partition_figure(manifest, "x", trace, units)
    top, band, plane = fig.axes
    np.testing.assert_array_equal(top.lines[0].get_ydata(), mode)
    # the two subsets as shaded bands over their SH intervals (overlap 8-9 K)
    spans = sorted((p.get_y(), p.get_y() + p.get_height()) if hasattr(p, "get_y") else  # >= 3.9
                   tuple(sorted({v[1] for v in p.get_xy()})) for p in band.patches)  # Polygon
    assert spans == [(2.0, 9.0), (8.0, 15.0)]
    thresholds = sorted(line.get_ydata()[0] for line in band.lines if line.get_linestyle() == "--")
    assert thresholds == [8.0, 9.0]
    # the trajectory drawn from the selector's column, in the active mode's colour
    curves = [line for line in band.lines if line.get_linestyle() == "-"]
    np.testing.assert_array_equal(curves[0].get_ydata(), sh[:3])   # to the first switch
    assert to_rgb(curves[0].get_color()) == to_rgb(MODE_COLORS[0])
    assert to_rgb(curves[1].get_color()) == to_rgb(MODE_COLORS[1])
    up = [line for line in band.lines if line.get_marker() == "^"][0]
    down = [line for line in band.lines if line.get_marker() == "v"][0]
    assert (list(up.get_xdata()), list(up.get_ydata())) == ([2.0], [9.3])
    assert (list(down.get_xdata()), list(down.get_ydata())) == ([5.0], [7.9])
    # the scheduling plane: both subsets' boxes in kPa x K, the switches at their (pe, SH)
    boxes = [line for line in plane.lines if len(line.get_xdata()) == 5]
    assert sorted((min(b.get_ydata()), max(b.get_ydata())) for b in boxes) == [(2, 9), (8, 15)]
    assert all(np.allclose(sorted(set(b.get_xdata())), [180.0, 220.0]) for b in boxes)
    up_plane = [line for line in plane.lines if line.get_marker() == "^"][0]
    np.testing.assert_allclose(up_plane.get_xdata(), [pe[2] * 1e-3])
