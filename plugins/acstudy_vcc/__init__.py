"""acstudy_vcc: moving-boundary vapour-compression-cycle plants with R134a/R1234yf properties.

Plants: "vcc-mbm" (ODE Z(x) xdot = f, exact charge invariant, 12 states, 11-state charge-
preserving linearization) and "vcc-descriptor" (the same physics as a DAE with the mass flows
algebraic) and "vcc-switched" (the evaporator floods and recovers, the condenser gains and loses
zones, the compressor clutch starts and stops the cycle: mode switching located inside the
sample, the charge kept across every switch). Signals: "sc03-compressor-speed" and
"sc03-condenser-air" map the SC03 drive cycle to compressor speed and condenser air flow.
"""

from importlib import import_module

from acstudy import hookimpl

_EXPORTS = {"VccParams": "acstudy_vcc.parameters", "VccPlant": "acstudy_vcc.plant",
            "make_mbm": "acstudy_vcc.plant", "make_descriptor": "acstudy_vcc.plant"}
__all__ = list(_EXPORTS)


def __getattr__(name: str):
    """The exports, imported on first access (registering the plugin imports nothing heavy)."""
    if name not in _EXPORTS:
        raise AttributeError(f"module 'acstudy_vcc' has no attribute {name!r}")
    return getattr(import_module(_EXPORTS[name]), name)


@hookimpl
def acstudy_register_plants(register):
    register("vcc-mbm", "acstudy_vcc.plant:make_mbm", params="acstudy_vcc.parameters:VccParams",
             signals="acstudy_vcc.plant:plant_signals",
             summary="A/C cycle, moving-boundary evaporator (2 zones) and condenser (3 zones), "
                     "exact charge invariant, compiled stiff simulator")
    register("vcc-descriptor", "acstudy_vcc.plant:make_descriptor",
             params="acstudy_vcc.parameters:VccParams", signals="acstudy_vcc.plant:plant_signals",
             summary="vcc-mbm as a descriptor system (mass flows algebraic): E xdot = F")
    register("vcc-switched", "acstudy_vcc.switched_plant:make_switched",
             params="acstudy_vcc.switched_parameters:SwitchedParams",
             signals="acstudy_vcc.switched_plant:switched_signals",
             summary="vcc-mbm with switching heat exchangers (evaporator flooded / dry, "
                     "condenser zones appearing and vanishing) and a compressor clutch, events "
                     "located inside the sample, charge kept across switches")


@hookimpl
def acstudy_register_metrics(register):
    register("first_law", "acstudy_vcc.switched_audit:first_law",
             params="acstudy_vcc.switched_audit:FirstLawParams",
             summary="vcc-switched: first-law residual (stored energy change minus the "
                     "integrated heat and work), J and relative to the energy throughput")


@hookimpl
def acstudy_register_signals(register):
    register("sc03-compressor-speed", "acstudy_vcc.sc03:compressor_speed_source",
             params="acstudy_vcc.sc03:CompressorSpeedParams",
             summary="SC03 drive cycle -> compressor speed (gear map, pulley), rpm")
    register("sc03-condenser-air", "acstudy_vcc.sc03:condenser_air_source",
             params="acstudy_vcc.sc03:CondenserAirParams",
             summary="SC03 drive cycle -> condenser air flow (fan + ram air), kg/s")
