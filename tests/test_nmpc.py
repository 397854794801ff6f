"""Controller "nmpc": the collocation scheme against closed forms, the OCP against do-mpc (an
independent implementation of the same problem), the soft bound, the real-time iteration
against IPOPT, and the controller contract (acstudy.testing).

The tests marked slow solve the NLP with exact Hessians in CasADi's virtual machine (about 20 s
each) or use the compiled model library (compiled once per machine, about 5 minutes)."""

import warnings

import numpy as np
import pytest

from scipy.linalg import lu_factor, lu_solve

from acstudy_control.nmpc_model import _lu_solved, radau_tableau
from acstudy_control.nmpc_ocp import IpoptSolver, Plan, Problem, shifted
from acstudy_control.nmpc_params import NmpcParams


def test_radau_tableau_is_radau_iia():
    """Radau IIA, 2 stages: c = (1/3, 1), A = [[5/12, -1/12], [3/4, 1/4]]; 1 stage: implicit
    Euler; 3 stages: b = last row of A, A 1 = c, and the row sums reproduce c."""
    np.testing.assert_allclose(radau_tableau(2), [[5 / 12, -1 / 12], [3 / 4, 1 / 4]],
                               atol=1e-14)
    np.testing.assert_allclose(radau_tableau(1), [[1.0]])
    A = radau_tableau(3)
    s6 = np.sqrt(6.0)
    np.testing.assert_allclose(A.sum(axis=1), [(4 - s6) / 10, (4 + s6) / 10, 1.0],
                               atol=1e-14)
    np.testing.assert_allclose(A[-1], [(16 - s6) / 36, (16 + s6) / 36, 1 / 9], atol=1e-14)


def test_collocation_of_a_linear_ode_is_the_pade_approximant():
    """On x' = lam x one Radau IIA step of 2 stages is the (1, 2) Pade approximant of
    exp(lam h): (1 + lam h / 3) / (1 - 2 lam h / 3 + (lam h)^2 / 6)."""
    A = radau_tableau(2)
    for z in (-0.1, -1.0, -50.0):
        stages = np.linalg.solve(np.eye(2) - z * A, np.ones(2))  # X_j / x0
        growth = stages[-1]
        assert growth == pytest.approx((1 + z / 3) / (1 - 2 * z / 3 + z * z / 6), rel=1e-12)


def test_the_newton_steps_solve_as_scipys_lu_solve():
    """The simplified Newton's solve with a factored Jacobian: A x = b to round-off on a random
    36 x 36 system, the same values as scipy.linalg.lu_solve (one LAPACK routine), and a
    non-finite right-hand side gives a non-finite step (where the iteration stops)."""
    rng = np.random.default_rng(3)
    A, b = rng.standard_normal((36, 36)), rng.standard_normal(36)
    factored = lu_factor(A)
    x = _lu_solved(factored, b)
    np.testing.assert_allclose(A @ x, b, atol=1e-10)
    assert np.array_equal(x, lu_solve(factored, b))
    b[5] = np.nan
    assert not np.isfinite(_lu_solved(factored, b)).all()


def test_shift_moves_the_plan_by_one_interval_fraction():
    plan = Plan(np.arange(4.0)[:, None] * [1.0, 2.0], np.zeros((3, 2, 2)),
                np.arange(3.0)[:, None] * [1.0, 1.0], np.zeros((2, 1)))
    half = shifted(plan, 0.5)
    np.testing.assert_allclose(half.X[:, 0], [0.5, 1.5, 2.5, 3.0])
    np.testing.assert_allclose(shifted(plan, 1.0).U[:, 0], [1.0, 2.0, 2.0])


def test_params_refuse_a_horizon_shorter_than_an_interval():
    with pytest.raises(ValueError, match="horizon"):
        NmpcParams(horizon=0.5, interval=1.0)


@pytest.fixture(scope="module")
def plant():
    from acstudy_vcc import make_mbm
    return make_mbm()


def _problem(model, point, N, bounded=True, rates=(np.inf, np.inf)):
    out = [s.name for s in model.outputs]
    return Problem(intervals=N, interval=1.0, sample_time=0.1, stages=2,
                   tracked=np.array([out.index("pe"), out.index("SH")]),
                   tracking_scales=np.array([1000.0, 0.5]), move_scales=np.array([50.0, 1.0]),
                   lower=np.array([s.lower for s in model.inputs]),
                   upper=np.array([s.upper for s in model.inputs]), rates=np.array(rates),
                   bounded=np.array([out.index("SH")] if bounded else [], dtype=int),
                   bound_lower=np.array([2.0] if bounded else []),
                   penalties=np.array([1000.0] if bounded else []),
                   disturbances=point.disturbances)


def _ipopt(model, problem, point, references):
    solver = IpoptSolver(problem, model.residual, model.output_function, model.theta,
                         model.state_scales, {"tol": 1e-12, "max_iter": 200,
                                              "hessian_approximation": "exact"})
    outcome = solver.step(Plan.steady(problem, point.state, point.inputs), point.state,
                          point.inputs, references, np.zeros(len(model.outputs)))
    assert outcome.success
    return outcome


@pytest.mark.slow
def test_first_move_equals_do_mpcs_on_a_frozen_instance(plant):
    """The same OCP (3 intervals of 1 s, Radau collocation of degree 2, pe and SH tracking,
    input-move weights, input bounds, SH >= 2 K soft with an L1 penalty) in do-mpc: its first
    move agrees to 1e-6 of each input's range. do-mpc's tracking and soft bound at the
    interval starts k = 0..N-1 plus its terminal cost at N differ from nmpc's (nodes 1..N,
    bound at 1..N-1) only by terms of the fixed x_0."""
    do_mpc = pytest.importorskip("do_mpc")
    point = plant.trim({"pe": 2.0e5, "SH": 8.0})
    model = plant.symbolic_model()
    N = 3
    problem = _problem(model, point, N)
    r = np.array([2.05e5, 8.0])
    mine = _ipopt(model, problem, point, np.tile(r, (N, 1))).plan.U[0]

    out = [s.name for s in model.outputs]
    dm = do_mpc.model.Model("continuous", "MX")
    x = dm.set_variable("_x", "x", (len(model.states), 1))
    u = dm.set_variable("_u", "u", (len(model.inputs), 1))
    d = point.disturbances
    dm.set_rhs("x", model.xdot(x, u, d, model.theta))
    y = model.output_function(x, point.inputs, d, model.theta)  # pe, SH do not depend on u
    dm.set_expression("pe", y[out.index("pe")])
    dm.set_expression("SH", y[out.index("SH")])
    dm.setup()
    mpc = do_mpc.controller.MPC(dm)
    mpc.settings.n_horizon, mpc.settings.t_step = N, 1.0
    mpc.settings.state_discretization = "collocation"
    mpc.settings.collocation_type, mpc.settings.collocation_deg = "radau", 2
    mpc.settings.collocation_ni = 1
    mpc.settings.nlpsol_opts = {"ipopt.tol": 1e-12, "ipopt.print_level": 0,
                                "print_time": False, "ipopt.max_iter": 200}
    mpc.settings.supress_ipopt_output()
    cost = ((dm.aux["pe"] - r[0]) / 1000.0) ** 2 + ((dm.aux["SH"] - r[1]) / 0.5) ** 2
    mpc.set_objective(lterm=cost, mterm=cost)
    mpc.set_rterm(u=1 / np.array([50.0, 1.0]) ** 2)
    mpc.bounds["lower", "_u", "u"] = problem.lower
    mpc.bounds["upper", "_u", "u"] = problem.upper
    mpc.set_nl_cons("SH_low", 2.0 - dm.aux["SH"], ub=0.0, soft_constraint=True,
                    penalty_term_cons=1000.0)
    mpc.scaling["_x", "x"] = model.state_scales
    mpc.setup()
    mpc.x0, mpc.u0 = point.state, point.inputs
    mpc.set_initial_guess()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        theirs = np.asarray(mpc.make_step(point.state)).ravel()
    assert mpc.solver_stats["success"]
    span = problem.upper - problem.lower
    assert np.all(np.abs(mine - theirs) <= 1e-6 * span), (mine, theirs)
    assert np.all(np.abs(mine - point.inputs) > 1e-3 * span)  # the step moved both inputs


@pytest.mark.slow
def test_the_soft_bound_binds_where_the_unconstrained_optimum_crosses_it(plant):
    """SH 3 K, its reference 0.5 K below the 2 K bound: unconstrained, the predicted SH goes
    below 1.5 K; with the bound it stays at 2 K (to the solver's tolerance) at the bounded
    nodes, the slack zero (the penalty is above the bound's multiplier)."""
    point = plant.trim({"pe": 2.0e5, "SH": 3.0})
    model = plant.symbolic_model()
    out = [s.name for s in model.outputs]
    N = 3
    references = np.tile([2.0e5, 0.5], (N, 1))

    def predicted_sh(plan):
        return np.array([model.outputs_at(plan.X[k], plan.U[k - 1], point.disturbances)[
            out.index("SH")] for k in range(1, N)])

    free = _ipopt(model, _problem(model, point, N, bounded=False), point, references)
    assert predicted_sh(free.plan).min() < 1.5
    bound = _ipopt(model, _problem(model, point, N), point, references)
    np.testing.assert_allclose(predicted_sh(bound.plan), 2.0, atol=1e-6)
    assert np.all(np.abs(bound.plan.E) < 1e-6)


@pytest.mark.slow
def test_simplified_newton_reaches_the_collocation_root(plant):
    """One 0.1 s interval of the observer's prediction, by simplified Newton from no Jacobian, a
    stale one (factored at another input and state), the one it returned and a useless one (the
    identity: it fails, and the iteration starts again with a Jacobian of its own), against
    CasADi's Newton rootfinder on the symbolic collocation equations (exact Jacobian every
    step): the same end state to 1e-9 of the state scales."""
    import casadi as ca
    from scipy.linalg import lu_factor
    from acstudy_control.nmpc_model import Discretization, compiled_model
    point = plant.trim({"pe": 2.0e5, "SH": 8.0})
    model = plant.symbolic_model()
    disc = Discretization(model, compiled_model(model), stages=2)
    x, d, h = np.asarray(point.state), np.asarray(point.disturbances), 0.1
    u = np.asarray(point.inputs) * [1.1, 0.9]
    nx, A = len(x), radau_tableau(2)
    V = ca.MX.sym("V", 2 * nx)
    stages = [V[j * nx:(j + 1) * nx] for j in range(2)]
    G = ca.vertcat(*[model.residual(x + h * sum(A[j, l] * stages[l] for l in range(2)),
                                    stages[j], u, d, model.theta) for j in range(2)])
    root = ca.rootfinder("root", "newton", ca.Function("G", [V], [G]),
                         {"abstol": 1e-9, "abstolStep": 1e-13, "max_iter": 50})
    exact = np.asarray(root(np.zeros(2 * nx))).ravel().reshape(2, nx)
    x_exact = x + h * (A[-1] @ exact)
    scales = np.asarray(model.state_scales)
    _, _, stale = disc.simulate(x * 1.01, np.asarray(point.inputs), d, h)
    ends = []
    for jacobian in (None, stale, lu_factor(np.eye(2 * nx))):
        x_end, _, used = disc.simulate(x, u, d, h, None, jacobian)
        ends.append(x_end)
    ends.append(disc.simulate(x, u, d, h, None, used)[0])
    for x_end in ends:
        assert np.max(np.abs(x_end - x_exact) / scales) < 1e-9


@pytest.mark.slow
def test_real_time_iterations_converge_to_ipopts_optimum(plant):
    """Repeated real-time iterations at a fixed state (each QP from the last plan) reach the
    NLP's optimum as IPOPT finds it on the compiled model (5 intervals, the rate limit of Nc
    and the SH bound in play): Gauss-Newton's fixed point is the NLP's KKT point."""
    from acstudy_control.nmpc_model import Discretization, compiled_model
    from acstudy_control.nmpc_ocp import RtiSolver
    point = plant.trim({"pe": 2.0e5, "SH": 3.0})
    model = plant.symbolic_model()
    compiled = compiled_model(model)
    N = 5
    problem = _problem(model, point, N, rates=(300.0, 5.0))
    references, d_hat = np.tile([2.05e5, 1.0], (N, 1)), np.zeros(len(model.outputs))
    ipopt = IpoptSolver(problem, compiled.residual, compiled.outputs, model.theta,
                        model.state_scales, {"tol": 1e-10, "max_iter": 500,
                                             "hessian_approximation": "limited-memory"})
    steady = Plan.steady(problem, point.state, point.inputs)
    optimum = ipopt.step(steady, point.state, point.inputs, references, d_hat)
    assert optimum.success
    rti = RtiSolver(problem, Discretization(model, compiled, stages=2), "qpoases")
    plan = steady
    for _ in range(6):
        outcome = rti.step(plan, point.state, point.inputs, references, d_hat)
        assert outcome.success
        plan = outcome.plan
    span = problem.upper - problem.lower
    assert np.all(np.abs(plan.U - optimum.plan.U) <= 1e-6 * span)
    assert abs(plan.U[0, 0] - point.inputs[0]) == pytest.approx(300.0 * 0.1)  # the rate limit


@pytest.mark.slow
@pytest.mark.parametrize("solver", ["rti", "ipopt"])
def test_conformance(plant, solver):
    from acstudy.testing import check_controller
    from acstudy_control.nmpc import make_nmpc
    check_controller(make_nmpc, NmpcParams(solver=solver, horizon=10.0), plant,
                     {"pe": 2.0e5, "SH": 8.0}, steps=20)


@pytest.mark.slow
def test_solve_every_holds_the_plans_first_input_between_solves(plant):
    """solve_every = 5: a solve at samples 0, 5, 10 only (its CPU time logged there, 0 in
    between), the command held in between at the last solve's first input; a rate longer than
    one interval is refused."""
    from acstudy import ControllerContext
    from acstudy.measurements import Measurements
    from acstudy_control.nmpc import make_nmpc
    point = plant.trim({"pe": 2.0e5, "SH": 8.0})

    def context(sample_time):
        return ControllerContext(plant=plant, signals=plant.signals, tracked=("pe", "SH"),
                                 models={}, sample_time=sample_time, point=point,
                                 measured=Measurements(plant.signals).names, estimators={})
    params = NmpcParams(horizon=5.0, solve_every=5)
    controller = make_nmpc(params, context(0.1))
    y = np.array(point.outputs)[[plant.signals.index("outputs", n)
                                 for n in Measurements(plant.signals).names]]
    commands, cpu = [], []
    for k in range(12):
        u = controller.step(0.1 * k, y, np.array([2.1e5, 8.0]))
        controller.applied(u)
        commands.append(u)
        cpu.append(controller.internals()[1])
    solved = [k for k, c in enumerate(cpu) if c > 0]
    assert solved == [0, 5, 10]
    for k in range(12):
        last = max(s for s in solved if s <= k)
        np.testing.assert_array_equal(commands[k], commands[last])
    assert not np.array_equal(commands[0], commands[5])  # the reference step is being taken
    with pytest.raises(ValueError, match="solve_every .* longer than one interval"):
        make_nmpc(NmpcParams(horizon=5.0, solve_every=11), context(0.1))
