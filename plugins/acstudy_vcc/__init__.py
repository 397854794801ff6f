"""acstudy_vcc: moving-boundary vapour-compression-cycle plants with R134a/R1234yf properties.

Plants: "vcc-mbm" (ODE Z(x) xdot = f, exact charge invariant, 12 states, 11-state charge-
preserving linearization) and "vcc-descriptor" (the same physics as a DAE with the mass flows
algebraic). Signals: "sc03-compressor-speed" and "sc03-condenser-air" map the SC03 drive cycle
to compressor speed and condenser air flow.
"""

from acstudy import hookimpl
from acstudy_vcc.parameters import VccParams
from acstudy_vcc.plant import VccPlant, make_descriptor, make_mbm
from acstudy_vcc.sc03 import (CompressorSpeedParams, CondenserAirParams, compressor_speed_source,
                              condenser_air_source)

__all__ = ["VccParams", "VccPlant", "make_mbm", "make_descriptor"]


@hookimpl
def acstudy_register_plants(register):
    register("vcc-mbm", make_mbm, params=VccParams,
             summary="A/C cycle, moving-boundary evaporator (2 zones) and condenser (3 zones), "
                     "exact charge invariant, compiled stiff simulator")
    register("vcc-descriptor", make_descriptor, params=VccParams,
             summary="vcc-mbm as a descriptor system (mass flows algebraic): E xdot = F")


@hookimpl
def acstudy_register_signals(register):
    register("sc03-compressor-speed", compressor_speed_source, params=CompressorSpeedParams,
             summary="SC03 drive cycle -> compressor speed (gear map, pulley), rpm")
    register("sc03-condenser-air", condenser_air_source, params=CondenserAirParams,
             summary="SC03 drive cycle -> condenser air flow (fan + ram air), kg/s")
