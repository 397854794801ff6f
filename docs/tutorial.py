# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # acstudy from Python
#
# This notebook declares two studies in Python, runs them, and reads their results back:
#
# 1. the linearized quadruple tank (plant `lti`): two PI tunings and a gridded LPV H-inf
#    design on reference steps and an inflow pulse;
# 2. the moving-boundary A/C plant (`vcc-mbm`) for 90 s: two PI tunings on an evaporator
#    pressure step;
#
# then hands the tank's linearization and the H-inf design to python-control.
#
# It is kept as a [jupytext](https://jupytext.readthedocs.io) percent script: open it in
# Jupyter (with jupytext installed) or make a notebook of it with
# `jupytext --to notebook docs/tutorial.py`; `python docs/tutorial.py` runs it as a plain script.
# `tests/test_tutorial.py` executes it in a Jupyter kernel, so every cell below runs as shown.
# Results go to `results/` under the working directory, as with `acstudy run`; a second
# execution reuses every completed run and cached design.

# %%
# %matplotlib inline
import control
import numpy as np
import pandas as pd

import acstudy
from acstudy_lti.plant import LtiParams, LtiPlant  # the tank plant's own classes

# %% [markdown]
# ## A study declared as a dict
#
# A study is what a study file holds (see the README's "Study files"): here a Python dict. The
# plant is the quadruple tank of Johansson (2000) in deviation variables: levels `y1`, `y2`
# in V, pump voltages `v1`, `v2` in V, inflows `q1`, `q2` in cm^3/s. The first PI tuning is
# the baseline that relative indices (and the overall index J) are measured against.

# %%
tank = {
    "A": [[-0.0161, 0.0, 0.0418, 0.0], [0.0, -0.0112, 0.0, 0.0332],
          [0.0, 0.0, -0.0418, 0.0], [0.0, 0.0, 0.0, -0.0332]],
    "B": [[0.0833, 0.0], [0.0, 0.0628], [0.0, 0.0479], [0.0313, 0.0]],
    "C": [[0.5, 0.0, 0.0, 0.0], [0.0, 0.5, 0.0, 0.0]],
    "D": [[0.0, 0.0], [0.0, 0.0]],
    "Bd": [[0.0357, 0.0], [0.0, 0.03125], [0.0, 0.0], [0.0, 0.0]],
    "Dd": [[0.0, 0.0], [0.0, 0.0]],
    "states": [{"name": f"h{i}", "unit": "cm"} for i in range(1, 5)],
    "inputs": [{"name": f"v{i}", "unit": "V", "lower": -3.0, "upper": 3.0} for i in (1, 2)],
    "outputs": [{"name": f"y{i}", "unit": "V"} for i in (1, 2)],
    "disturbances": [{"name": f"q{i}", "unit": "cm^3/s"} for i in (1, 2)],
}
pairs = [("y1", "v1"), ("y2", "v2")]
noise = {"y1": {"std": 0.01}, "y2": {"std": 0.01}}
tank_study = {
    "schema": 2,
    "name": "tutorial-tank",
    "seed": 0,
    "plant": {"plugin": "lti", "params": tank},
    # the H-inf design model: Jacobian linearizations trimmed on a 2 x 2 grid of levels
    "models": {"grid": {"plugin": "jacobian-grid", "params": {
        "scheduling": ["y1", "y2"], "trim": {"y1": [-1.0, 1.0, 2], "y2": [-1.0, 1.0, 2]},
        "dense": {"y1": 3, "y2": 3}}}},
    "controllers": {
        "pid-simc": {"plugin": "pid", "baseline": True, "params": {"loops": [
            {"output": y, "input": u, "tau_c": 20.0} for y, u in pairs]}},
        "pid-fast": {"plugin": "pid", "params": {"loops": [
            {"output": y, "input": u, "kp": 3.0, "ti": 30.0} for y, u in pairs]}},
        "hinf": {"plugin": "hinf-lpv", "params": {
            "model": "grid", "synthesis": "grid", "design_points": {"y1": 2, "y2": 2},
            "disturbances": ["q1", "q2"], "error_gain": [1.0], "error_pole": [0.01],
            "control_weight": [0.5], "noise": [0.02], "pole_limit": 0.0,
            "integral_action": True}},
    },
    "scenarios": {
        "steps": {"duration": 600.0, "sample_time": 0.5, "noise": noise, "references": {
            "y1": {"kind": "steps", "initial": 0.0, "steps": [[50.0, 1.0]]},
            "y2": {"kind": "ramps", "points": [[0.0, 0.0], [250.0, 0.0], [300.0, -0.5]]}}},
        "inflow-pulse": {"duration": 600.0, "sample_time": 0.5, "noise": noise,
                         "references": {"y1": {"kind": "constant", "value": 0.0},
                                        "y2": {"kind": "constant", "value": 0.0}},
                         "disturbances": {"q1": {"kind": "pulse", "base": 0.0,
                                                 "amplitude": 2.0, "period": 200.0,
                                                 "width": 100.0, "start": 50.0}}},
    },
}

# %% [markdown]
# `acstudy.validate` checks a study without running it: it returns the run ids (controller x
# scenario x seed) or raises `acstudy.StudyError` with one `FILE: key.path: message` line per
# problem, exactly what `acstudy validate` prints.

# %%
acstudy.validate(tank_study)

# %%
try:
    acstudy.validate({**tank_study, "seed": -1})
except acstudy.StudyError as error:
    print(error)

# %% [markdown]
# ## Running it
#
# `acstudy.run` designs the controllers (cached), simulates every run in closed loop and
# writes the results directory (`results/tutorial-tank/`), then returns its `Results`.

# %%
tank_results = acstudy.run(tank_study)
tank_results

# %%
tank_results.runs

# %% [markdown]
# A results directory is read back with `acstudy.load`, in this or a later session (a run's
# failure reason, if one failed, is in `failed`):

# %%
tank_results = acstudy.load("results/tutorial-tank")
tank_results.failed

# %% [markdown]
# `metrics` is a tidy table, one row per run, metric and signal, with its unit and its value
# relative to the baseline's on the same scenario and seed. J, the overall index, weighs the
# relative IAE, ITAE and IAVU: below 1 is better than the baseline.

# %%
metrics = tank_results.metrics
J_tank = metrics.query("metric == 'J'").pivot_table(index="controller", columns="scenario",
                                                    values="value")
J_tank

# %%
metrics.query("metric == 'IAE'").pivot_table(index=["controller", "signal"],
                                             columns="scenario", values="relative").round(3)

# %% [markdown]
# What the H-inf plugin reports of its design: the certified H-inf level gamma and the order.

# %%
tank_results.design("hinf")

# %% [markdown]
# ## Traces and plots
#
# A run's trace is a DataFrame indexed by time (s); every column's unit is in
# `.attrs["units"]`. `plot` draws the tracked outputs of the chosen runs, their references
# dashed.

# %%
trace = tank_results.trace("hinf--steps--seed0")
print(trace.attrs["units"]["output/y1"], trace.attrs["units"]["input/v1"])
trace[["reference/y1", "output/y1", "input/v1"]].iloc[::200]

# %%
steps_figure = tank_results.plot(scenario="steps")
steps_figure

# %%
inputs_figure = tank_results.plot(scenario="inflow-pulse", signals=["y1", "v1"])
inputs_figure

# %% [markdown]
# ## The A/C plant, briefly
#
# The same calls on the moving-boundary vapour-compression plant (`vcc-mbm`, R134a properties
# from CoolProp; its first use on a machine compiles a C library, about a minute, cached
# afterwards). This study is TOML text, as a study file holds it: two SIMC-tuned PI controllers
# (compressor speed `Nc` -> evaporator pressure `pe`, valve opening `alpha` -> superheat `SH`)
# with different closed-loop time constants, on a 10 kPa pressure step held for a minute.

# %%
ac_study = """
schema = 2
name = "tutorial-ac"
seed = 0

[plant]
plugin = "vcc-mbm"
params = { system = "automotive-r134a" }

[controllers.pid]
plugin = "pid"
baseline = true
params.loops = [{ output = "pe", input = "Nc", tau_c = 5.0 },
                { output = "SH", input = "alpha", tau_c = 10.0 }]

[controllers.pid-slow]
plugin = "pid"
params.loops = [{ output = "pe", input = "Nc", tau_c = 15.0 },
                { output = "SH", input = "alpha", tau_c = 30.0 }]

[scenarios.pe-step]
duration = 90.0                 # s
sample_time = 0.1               # s
references.pe = { kind = "ramps", points = [[0, 200e3], [20, 200e3], [30, 210e3], [90, 210e3]] }
references.SH = { kind = "constant", value = 8.0 }
noise = { pe = { std = 300.0 }, T_eo = { std = 0.05 } }
"""
ac_results = acstudy.run(ac_study)
ac_results.metrics.query("metric in ['J', 'IAE', 'IAVU']").pivot_table(
    index="controller", columns=["metric", "signal"], values="relative").round(3)

# %%
ac_figure = ac_results.plot(scenario="pe-step", signals=["pe", "SH", "Nc", "alpha"])
ac_figure

# %% [markdown]
# Comparing controllers across both studies: J per controller over its scenarios (the mean,
# and the worst), best first within each study.

# %%
both = pd.concat({"tank": tank_results.metrics, "A/C": ac_results.metrics}, names=["study"])
(both.query("metric == 'J'").groupby(["study", "controller"])["value"]
 .agg(["mean", "max"]).sort_values(["study", "mean"]).round(3))

# %% [markdown]
# ## To python-control
#
# A plant's linearization at an operating point becomes a continuous-time `StateSpace` whose
# inputs are the plant's inputs then its disturbances and whose outputs are the plant's
# outputs, named as the signals. For the tank (here built directly from the plugin's classes
# and the study's params) its DC gain from the pumps is the declared plant's
# -C A^-1 B.

# %%
plant = LtiPlant(LtiParams.model_validate(tank))
point = plant.trim({"y1": 0.0, "y2": 0.0})
tank_system = plant.linearize(point).to_statespace()
pumps = tank_system[["y1", "y2"], ["v1", "v2"]]
dc_gain = control.dcgain(pumps)
dc_gain

# %% [markdown]
# The magnitude of its frequency response at one frequency (rad/s), here from `v1` to `y1`:

# %%
omega = 0.01  # rad/s
response = control.frequency_response(pumps, [omega])
magnitude = float(response.magnitude[0, 0, 0])
print(f"|G_y1,v1(j {omega})| = {magnitude:.4f} V/V, "
      f"{20 * np.log10(magnitude):.2f} dB (DC: {dc_gain[0, 0]:.4f})")

# %% [markdown]
# A design is rebuilt from the results directory's design cache (never designed again: a
# missing design raises `acstudy.ResultError`), and an H-inf LPV design frozen at a scheduling
# point is a discrete `StateSpace` from the tracking errors `e_y1`, `e_y2` to the input
# deviations `v1`, `v2`, with the scenario's sample time.

# %%
hinf = tank_results.controller("hinf", "steps")
frozen = hinf.to_statespace({"y1": 0.0, "y2": 0.0})
print(frozen.input_labels, frozen.output_labels, frozen.dt, "s")

# %% [markdown]
# The loop closed with the tank sampled at the same rate (zero-order hold): its poles are
# inside the unit circle, the frozen loop at that point is stable.

# %%
plant_d = control.c2d(pumps, frozen.dt, method="zoh")
loop = control.feedback(plant_d * frozen, np.eye(2))
loop_poles = loop.poles()
print("closed-loop spectral radius:", round(float(np.max(np.abs(loop_poles))), 4))
