"""The SC03 drive cycle (US EPA SFTP air-conditioning test, 600 s at 1 Hz, package data
``data/sc03.csv``) mapped to the plant's engine-driven compressor speed and condenser air flow.

Compressor speed: engine speed from the vehicle speed through a gear/ratio map (a speed-based
shift schedule, idle below the launch speed), times the belt pulley ratio, clamped to the
compressor limits:

    N_engine = max(N_idle, v / r_wheel * i_gear(v) * i_final * 60 / (2 pi)),
    Nc = clip(i_pulley * N_engine, Nc_min, Nc_max).

Condenser air flow: fan flow plus ram air proportional to vehicle speed, clamped:

    m_ca = min(m_fan + k_ram * v, m_max).

Both are ``factory(params, context) -> source`` with ``source(t)`` (t in s, float or array)
returning values of the same shape; before ``start`` and after the cycle the vehicle stands.
"""

from __future__ import annotations

import math
from functools import cache
from importlib.resources import files

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator


@cache
def sc03_cycle() -> tuple[np.ndarray, np.ndarray]:
    """(time s, vehicle speed m/s) of the SC03 cycle."""
    text = files("acstudy_vcc").joinpath("data/sc03.csv").read_text()
    data = np.loadtxt(text.splitlines(), delimiter=",", skiprows=1)
    return data[:, 0], data[:, 1]


def vehicle_speed(t, start: float = 0.0):
    """SC03 vehicle speed (m/s) at time t (s); zero before ``start`` and after the cycle."""
    time, speed = sc03_cycle()
    tau = np.asarray(t, dtype=float) - start
    v = np.interp(tau, time, speed, left=0.0, right=0.0)
    return v if np.ndim(t) else float(v)


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class CompressorSpeedParams(_Strict):
    """Vehicle speed -> compressor speed (a mid-size car with a 5-speed gearbox)."""

    start: float = Field(0.0, description="time at which the cycle starts, s")
    wheel_radius: float = Field(0.31, gt=0, description="dynamic tyre radius, m")
    gear_ratios: list[float] = Field([3.5, 2.0, 1.35, 1.0, 0.8], min_length=1,
                                     description="gearbox ratios, 1st gear first, -")
    upshift_speeds: list[float] = Field([4.5, 8.5, 13.0, 19.0], description=(
        "vehicle speeds above which the next gear is engaged (one fewer than gears), m/s"))
    final_drive: float = Field(3.9, gt=0, description="final drive ratio, -")
    idle_speed: float = Field(800.0, gt=0, description="engine idle speed, rpm")
    pulley_ratio: float = Field(1.3, gt=0, description="compressor / engine pulley ratio, -")
    min_speed: float = Field(800.0, description="compressor speed lower clamp, rpm")
    max_speed: float = Field(4000.0, description="compressor speed upper clamp, rpm")

    @model_validator(mode="after")
    def _schedule(self):
        if len(self.upshift_speeds) != len(self.gear_ratios) - 1:
            raise ValueError("upshift_speeds needs one entry fewer than gear_ratios")
        if any(b <= a for a, b in zip(self.upshift_speeds, self.upshift_speeds[1:])):
            raise ValueError("upshift_speeds must increase")
        if self.min_speed > self.max_speed:
            raise ValueError("min_speed exceeds max_speed")
        return self


class CondenserAirParams(_Strict):
    """Vehicle speed -> condenser air mass flow (fan + ram air)."""

    start: float = Field(0.0, description="time at which the cycle starts, s")
    fan_flow: float = Field(0.35, ge=0, description="air flow of the fan at standstill, kg/s")
    ram_coefficient: float = Field(0.027, ge=0, description=(
        "ram air flow per vehicle speed (air density x effective grille area), kg/m"))
    max_flow: float = Field(1.0, gt=0, description="upper clamp of the air flow, kg/s")


def engine_speed(v, p: CompressorSpeedParams):
    """Engine speed (rpm) at vehicle speed v (m/s) with the shift schedule of ``p``."""
    v = np.asarray(v, dtype=float)
    gear = np.searchsorted(np.asarray(p.upshift_speeds), v, side="right")
    ratio = np.asarray(p.gear_ratios)[gear] * p.final_drive
    return np.maximum(p.idle_speed, v / p.wheel_radius * ratio * 60 / (2 * math.pi))


def compressor_speed_source(params: CompressorSpeedParams | None, context=None):
    """Signal "sc03-compressor-speed": compressor speed (rpm) over the SC03 cycle."""
    p = params or CompressorSpeedParams()

    def source(t):
        n = np.clip(p.pulley_ratio * engine_speed(vehicle_speed(t, p.start), p),
                    p.min_speed, p.max_speed)
        return n if np.ndim(t) else float(n)
    return source


def condenser_air_source(params: CondenserAirParams | None, context=None):
    """Signal "sc03-condenser-air": condenser air mass flow (kg/s) over the SC03 cycle."""
    p = params or CondenserAirParams()

    def source(t):
        m = np.minimum(p.fan_flow + p.ram_coefficient * np.asarray(vehicle_speed(t, p.start)),
                       p.max_flow)
        return m if np.ndim(t) else float(m)
    return source
