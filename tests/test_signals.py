"""Built-in signal kinds against their closed forms; noise statistics and reproducibility."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from acstudy import signals as sig

CTX = sig.SignalContext(study_dir=None)


def test_constant_and_steps():
    assert np.all(sig.constant(sig.ConstantParams(value=4.5), CTX)(np.arange(5.0)) == 4.5)
    source = sig.steps(sig.StepsParams(initial=1.0, steps=[(2.0, 3.0), (5.0, -1.0)]), CTX)
    t = np.array([0.0, 1.99, 2.0, 4.0, 5.0, 9.0])
    assert source(t).tolist() == [1.0, 1.0, 3.0, 3.0, -1.0, -1.0]


@given(st.floats(0, 100), st.floats(-5, 5), st.floats(-5, 5))
def test_ramps_interpolate_linearly(t, v0, v1):
    source = sig.ramps(sig.RampsParams(points=[(0.0, v0), (100.0, v1)]), CTX)
    assert source(t) == pytest.approx(v0 + (v1 - v0) * t / 100.0, abs=1e-9)


def test_ramps_hold_outside():
    source = sig.ramps(sig.RampsParams(points=[(10.0, 1.0), (20.0, 2.0)]), CTX)
    assert source(np.array([0.0, 30.0])).tolist() == [1.0, 2.0]


def test_pulse_duty_cycle_and_start():
    params = sig.PulseParams(base=0.12, amplitude=0.03, period=100.0, width=50.0, start=10.0)
    source = sig.pulse(params, CTX)
    t = np.arange(0.0, 1010.0, 0.5)
    values = source(t)
    assert values[t < 10.0].tolist() == [0.12] * int(np.sum(t < 10.0))
    on = values[(t >= 10.0)] > 0.13
    assert on.mean() == pytest.approx(0.5, abs=0.002)
    assert source(10.0) == pytest.approx(0.15) and source(60.0) == pytest.approx(0.12)


def test_sine():
    source = sig.sine(sig.SineParams(offset=1.0, amplitude=2.0, period=8.0), CTX)
    assert source(np.array([0.0, 2.0, 6.0])) == pytest.approx([1.0, 3.0, -1.0])


def test_table_reads_csv_relative_to_study(tmp_path):
    (tmp_path / "cycle.csv").write_text("time_s,speed\n0,0\n10,5\n20,5\n")
    params = sig.TableParams.model_validate(
        {"file": "cycle.csv", "value_column": "speed", "scale": 2.0},
        context={"study_dir": tmp_path})
    source = sig.table(params, sig.SignalContext(tmp_path))
    assert source(np.array([5.0, 15.0])).tolist() == [5.0, 10.0]


def test_table_missing_file_is_a_validation_error(tmp_path):
    with pytest.raises(ValueError, match="file not found"):
        sig.TableParams.model_validate({"file": "nope.csv", "value_column": "v"},
                                       context={"study_dir": tmp_path})


def test_noise_is_seeded_and_has_the_declared_std():
    std = np.array([300.0, 0.0, 0.05])
    a = sig.gaussian_noise(std, 20000, np.random.SeedSequence([1, 2]))
    b = sig.gaussian_noise(std, 20000, np.random.SeedSequence([1, 2]))
    c = sig.gaussian_noise(std, 20000, np.random.SeedSequence([1, 3]))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert a.std(axis=0) == pytest.approx(std, rel=0.03)
    assert np.all(a[:, 1] == 0.0)
