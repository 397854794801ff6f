"""What the core reads of the A/C cycle by role: the evaporator duty is the useful heat, the
compressor power the input power, their ratio the COP; the superheat must stay above 1 K, or
liquid may reach the compressor."""

from acstudy import SafetyBound, SignalRoles

SUPERHEAT_MIN = 1.0  # K

ROLES = SignalRoles(useful_heat="Q_e", input_power="W_c", efficiency="COP",
                    safety=(SafetyBound("SH", "above", SUPERHEAT_MIN),))
