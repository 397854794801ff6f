"""SC03 drive cycle data and its mapping to compressor speed and condenser air flow."""

import numpy as np
import pytest
from pydantic import ValidationError

from acstudy.plugins import default_registry
from acstudy_vcc.sc03 import (CompressorSpeedParams, CondenserAirParams, compressor_speed_source,
                              condenser_air_source, engine_speed, sc03_cycle, vehicle_speed)


def test_cycle_data_is_the_sc03_cycle():
    t, v = sc03_cycle()
    assert t[0] == 0 and t[-1] == 600 and np.all(np.diff(t) == 1)  # 600 s at 1 Hz
    assert v.max() == pytest.approx(24.5, abs=0.2)  # peak 54.8 mph
    assert v.min() == 0 and v[0] == 0


def test_engine_speed_follows_gears_and_idles():
    p = CompressorSpeedParams()
    assert engine_speed(0.0, p) == p.idle_speed
    # 20 m/s in 5th gear: v / r * 0.8 * 3.9 rad/s -> rpm
    assert engine_speed(20.0, p) == pytest.approx(20 / 0.31 * 0.8 * 3.9 * 60 / (2 * np.pi))
    # an upshift lowers the engine speed
    assert engine_speed(4.6, p) < engine_speed(4.4, p)


def test_sources_map_vehicle_speed_with_clamps():
    nc = compressor_speed_source(CompressorSpeedParams(), None)
    air = condenser_air_source(CondenserAirParams(), None)
    t = np.arange(0.0, 700.0, 0.1)
    n, m = nc(t), air(t)
    assert n.shape == t.shape and m.shape == t.shape
    assert isinstance(nc(100.0), float)
    assert n.min() == pytest.approx(1.3 * 800) and n.max() <= 4000
    assert m.min() == pytest.approx(0.35) and m.max() <= 1.0
    v = vehicle_speed(t)
    assert np.all(m == np.minimum(0.35 + 0.027 * v, 1.0))
    assert nc(650.0) == pytest.approx(1040.0)  # after the cycle the vehicle stands (idle)
    clamped = compressor_speed_source(CompressorSpeedParams(max_speed=2000.0), None)(t)
    assert clamped.max() == 2000.0
    shifted = compressor_speed_source(CompressorSpeedParams(start=50.0), None)
    assert shifted(150.0) == pytest.approx(nc(100.0))


def test_params_are_validated():
    with pytest.raises(ValidationError):
        CompressorSpeedParams(gear_ratios=[3.0, 2.0], upshift_speeds=[5.0, 9.0])
    with pytest.raises(ValidationError):
        CondenserAirParams(fan=0.3)


def test_registered_as_plugins():
    registry = default_registry()
    assert registry.get("signal", "sc03-compressor-speed").params is CompressorSpeedParams
    assert registry.get("signal", "sc03-condenser-air").params is CondenserAirParams
    assert registry.get("plant", "vcc-mbm").factory is not None
    assert registry.get("plant", "vcc-descriptor").factory is not None
