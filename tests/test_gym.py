"""acstudy.gym: gymnasium's own env checker passes on lti-demo and paper-global-tracking; the
reward adds up to minus the study's J (computed by the core's metrics); one step is one
sample of the plant (closed form on a first-order plant); held trim inputs keep the A/C plant
at its trim; leaving the declared output limits terminates the episode."""

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

gymnasium = pytest.importorskip("gymnasium")
from gymnasium.utils.env_checker import check_env  # noqa: E402

from acstudy import gym  # noqa: E402
from acstudy.metrics import relative_table  # noqa: E402
from acstudy.simulate import simulate  # noqa: E402
from acstudy.study import RunSpec  # noqa: E402
from conftest import small_study, write_study  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
LTI_DEMO = ROOT / "studies" / "lti-demo.toml"


@pytest.mark.parametrize("controller, normalize", [(None, False), (None, True),
                                                   ("pid-aggressive", True)])
def test_check_env_on_lti_demo(tmp_path, controller, normalize):
    env = gym.make(LTI_DEMO, "steps", controller, normalize=normalize, out=tmp_path)
    check_env(env, skip_render_check=True)
    assert env.action_names == ("v1", "v2")
    assert env.observation_names == ("measurement/y1", "measurement/y2", "reference/y1",
                                     "reference/y2")


def study_j(ws, controller, scenario, seed):
    """J of one run as a study computes it (core simulate, metrics and relative_table)."""
    baseline = ws.study.baseline
    rows, traces = [], {}
    for name in dict.fromkeys((baseline, controller)):
        spec = RunSpec(f"{name}--{scenario}--seed{seed}", name, scenario, seed)
        point = ws.initial_point(scenario)
        outcome = simulate(ws.plant, ws.controller(name, scenario), ws.setup(spec), point)
        assert outcome.status == "ok"
        traces[name] = outcome.trace
        rows += [{"run_id": spec.run_id, "controller": name, "scenario": scenario,
                  "seed": seed, **row} for row in ws.metrics(outcome.trace)]
    table = relative_table(pd.DataFrame(rows), baseline, ws.study.decl.index)
    j = table[(table.controller == controller) & (table.metric == "J")]["value"].item()
    return j, traces


@pytest.mark.parametrize("controller", ["pid-aggressive", "pid-simc"])
def test_return_is_minus_the_studys_j(tmp_path, controller):
    """With the study's controller and zero corrections an episode is the study's run of the
    same seed: its return is -J (of seed 0, the baseline run the reward is normalized by),
    less the last sample's input variation (which no step applies) and plus the first
    command's change from the trim (0: a bumpless start)."""
    env = gym.make(LTI_DEMO, "steps", controller, out=tmp_path)
    j, traces = study_j(env.unwrapped._ws, controller, "steps", seed=0)
    env.reset(seed=0)
    total, done = 0.0, False
    while not done:
        _, reward, terminated, truncated, _ = env.step(np.zeros(2))
        total += reward
        done = terminated or truncated
    assert not terminated
    ours, base = traces[controller], traces["pid-simc"]
    u, u0 = (np.column_stack([t.column("input", n) for n in ("v1", "v2")]) for t in (ours, base))
    weights = env.unwrapped._ws.study.decl.index
    share = weights["IAVU"] / sum(weights.values()) / 2  # IAVU's weight over its 2 inputs
    base_iavu = np.sum(np.abs(np.diff(u0, axis=0)), axis=0)
    correction = share * np.sum((np.abs(u[0] - env.unwrapped.point.inputs)
                                 - np.abs(u[-1] - u[-2])) / base_iavu)
    assert total == pytest.approx(-(j + correction), rel=1e-9)
    if controller == "pid-simc":
        assert j == 1.0


def first_order_env(tmp_path, **study):
    path = write_study(tmp_path / "small.toml", small_study(**study))
    return gym.make(path, "step", normalize=True, out=tmp_path / "out")


def test_one_step_is_one_sample_of_the_plant(tmp_path):
    """tau dy/dt = -y + u (tau 2 s, conftest): from y = 0 with u held for h = 0.1 s,
    y(h) = (1 - exp(-h / tau)) u; a = 0.5 on the range [-2, 2] is u = 1."""
    env = first_order_env(tmp_path)
    env.reset(seed=0)
    _, reward, *_, info = env.step(np.array([0.5]))
    assert info["t"] == pytest.approx(0.1)
    assert info["outputs"]["y"] == pytest.approx(1 - math.exp(-0.1 / 2.0), rel=1e-12)
    assert reward < 0


def test_leaving_the_declared_output_limits_terminates(tmp_path):
    study = small_study()
    study["plant"]["params"]["outputs"] = [{"name": "y", "unit": "K", "upper": 0.5}]
    env = first_order_env(tmp_path, plant=study["plant"])
    env.reset(seed=0)
    for _ in range(100):  # full input: y = 2 (1 - exp(-t / 2)) passes 0.5 at t = 0.575 s
        obs, reward, terminated, truncated, info = env.step(np.array([1.0]))
        if terminated:
            break
    assert terminated and not truncated
    assert reward == -env.unwrapped.failure_cost
    assert "y = 0.5" in info["failure"]
    assert info["t"] == pytest.approx(0.5)  # the last sample inside; the next is at 0.6 s
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.array([0.0]))


@pytest.fixture(scope="module")
def vcc_env(tmp_path_factory):
    env = gym.make(ROOT / "studies" / "paper-global-tracking.toml", "global-tracking",
                   duration=30.0, out=tmp_path_factory.mktemp("vcc"))
    yield env
    env.close()


def test_check_env_on_paper_global_tracking(vcc_env):
    check_env(vcc_env, skip_render_check=True)
    assert vcc_env.action_names == ("Nc", "alpha")
    assert "measurement/pe" in vcc_env.observation_names


def test_held_trim_inputs_keep_pe_at_its_trim(vcc_env):
    """The start is an equilibrium: holding its inputs for 300 samples, the true pe stays at
    the trim value and the measured pe scatters around it with the scenario's noise (300 Pa)."""
    point = vcc_env.point
    pe0 = point["pe"]
    index = vcc_env.observation_names.index("measurement/pe")
    obs, _ = vcc_env.reset(seed=3)
    measured, true = [obs[index]], []
    for _ in range(300):
        obs, _, terminated, truncated, info = vcc_env.step(point.inputs)
        assert not terminated
        measured.append(obs[index])
        true.append(info["outputs"]["pe"])
    assert truncated  # 30 s at 0.1 s
    assert np.max(np.abs(np.array(true) - pe0)) < 1e-4 * pe0
    deviation = np.array(measured) - pe0
    assert abs(np.mean(deviation)) < 4 * 300.0 / np.sqrt(len(deviation))
    assert np.std(deviation) == pytest.approx(300.0, rel=0.15)


def test_bad_requests_are_named(tmp_path):
    with pytest.raises(ValueError, match="no scenario 'nope'.*steps, inflow-pulse"):
        gym.make(LTI_DEMO, "nope", out=tmp_path)
    with pytest.raises(ValueError, match="no controller 'lqr'"):
        gym.make(LTI_DEMO, "steps", "lqr", out=tmp_path)
    with pytest.raises(ValueError, match=r"index weights \['settling_time'\]"):
        first_order_env(tmp_path, index={"IAE": 1.0, "settling_time": 1.0})
    study = small_study()
    study["plant"]["params"]["inputs"] = [{"name": "u", "unit": "W"}]  # no limits
    with pytest.raises(ValueError, match=r"inputs \['u'\] have infinite limits"):
        first_order_env(tmp_path, plant=study["plant"])


def test_a_clutch_scenario_is_refused(tmp_path):
    """The environment's loop does not freeze a controller while a clutch is released, so a
    scenario with a clutch is refused (before any plant is built) rather than run differently
    from acstudy run."""
    study = Path(__file__).resolve().parents[1] / "studies" / "startup-closed-loop.toml"
    with pytest.raises(ValueError, match="declares a clutch or a start-up strategy"):
        gym.make(study, "on-off-on", out=tmp_path)
