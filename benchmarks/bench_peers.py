"""Benchmark: our MPC step against its peers on the same QPs (cvxpy with Parameters, do-mpc).

Prints figures; asserts nothing (speed is machine-dependent). Run with
``.venv/bin/python benchmarks/bench_peers.py [--steps N] [--rounds R] [--interleave]``.

Problems: the case-1 closed loop (``rectangle``, AVPSMO-MPC, the batch
runner's order: observer -> reference -> tracker -> plant) is run for N steps
(default 400, the first 40 s: start-up transient with active |du| bounds,
then tracking) and, per step, the MPC's inputs are recorded: the state x_k
(6,), the reference horizon (Np + 1, 6), the previous torque u_{k-1} (4,) and
the nominal wheel speeds. Every solver then replays exactly these problems in
this order, so warm starts see the same sequence as in closed loop:

* ours: a fresh ``ModelPredictiveController``, ``previous_torque`` set to the
  recorded u_{k-1} before each step (the value it holds anyway: the replay is
  the recorded closed loop); it keeps its own plan for the shifted warm start.
  Timed: the wall time of ``mpc.step`` (prediction matrices + QP update +
  OSQP) and OSQP's own ``info.solve_time``.
* cvxpy, as its docs recommend for repeated solves: one DPP ``Problem`` with
  ``Parameter``s, compiled on the first solve, then ``solve(warm_start=True)``.
  The condensed Hessian 2 (Z^T Q Z + P) is quadratic in Z, so it cannot be a
  DPP parameter (``quad_form(du, P_param)`` is not DPP); the cost is written
  ``sum_squares(sqrt(Q) Z du + sqrt(Q) (x_free - r)) + sum_squares(sqrt(P) du)``
  with ``sqrt(Q) Z`` and ``sqrt(Q) (x_free - r)`` as Parameters (parameter x
  variable is DPP), which is our objective plus a constant; the bounds
  u_min - U_{k-1} <= E du <= u_max - U_{k-1} are Parameters, |du| <= du_max
  constants. Z and x_free come from
  ``ModelPredictiveController.prediction_matrices`` (our G_k/H_k). Backends:
  OSQP with our settings (eps_abs = eps_rel = 1e-7, polish off,
  check_termination 5, max_iter 4000) and Clarabel (defaults). Timed: the
  whole step (matrices + Parameter values + ``problem.solve``),
  ``problem.solve`` alone, and ``solver_stats.solve_time``.
* do-mpc (casadi): a discrete model with the state (p, v, u_prev) (3 + 3 + 4)
  and the input du (4): v+ = G22_k v + H2_k (u_prev + du), p+ = p + T v+
  (semi-implicit; p + T v for forward Euler, as ``mpc.semi_implicit``),
  u_prev+ = u_prev + du. G22_k, H2_k (from ``NominalDynamics.velocity_blocks``
  at our linearisation points: measured heading/yaw rate for stage 0, the
  reference's after) and the reference are time-varying parameters (tvp).
  lterm = |x_k - r_k|_Q^2 + |du_k|_P^2, mterm = |x_Np - r_Np|_Q^2 (the stage-0
  state term is a constant), rterm 0; bounds |du| <= 0.5 on the input and
  |u_prev| <= 6 on the states of stages 1..Np (= u_k .. u_{k+Np-1}); du_k = 0
  for k >= Nc through ``mpc.lb_opt_x / ub_opt_x`` after ``setup()``. That is
  our QP in its sparse (non-condensed) form. Solver: do-mpc's own, IPOPT with
  MUMPS and its default options, output silenced; do-mpc warm-starts it from
  the previous solution and multipliers. A second row hands the NLP do-mpc
  built (``mpc.nlp``) to casadi's ``qpsol`` with qpOASES in place of
  ``mpc.S`` (our swap, not a do-mpc setting; make_step is unchanged). Timed:
  the whole step (G/H + tvp values + ``make_step``), ``make_step`` alone, and
  casadi's ``t_wall_total`` of the solver.

Fairness: the first call of every solver (OSQP set-up, cvxpy compilation,
IPOPT start) is reported apart and left out of the statistics. By default each
solver replays the sequence in its own pass, as one controller in its process
would, in ``--rounds`` rounds (fresh instances) that alternate the solvers'
order, so a drift of the (shared, 2-core) machine's load does not favour one.
``--interleave`` calls all solvers step by step instead: then the peers evict
our small working set from the caches between calls and our step is slower.

Check: max over steps of |du_0 peer - du_0 ours| [N m] (target <= 1e-5),
du_0 ours being the torque rate ``mpc.step`` applies.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import os
import platform
import statistics
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from mwmr_control.mpc import ModelPredictiveController, MpcConfig  # noqa: E402
from mwmr_control.observers import make_observer  # noqa: E402
from mwmr_control.tracker import TrackingController  # noqa: E402
from mwmr_sim.plant import MecanumPlant  # noqa: E402
from mwmr_sim.scenario import load_scenario  # noqa: E402

from mwmr_control.frames import wrap_angle  # noqa: E402


@dataclass
class Problem:
    """The inputs of one MPC step, as the closed loop gave them."""

    state: np.ndarray  # x_k (6,)
    horizon: np.ndarray  # (Np + 1, 6)
    previous_torque: np.ndarray  # u_{k-1} (4,)
    wheel_speeds: np.ndarray  # nominal wheel speeds (4,)


@dataclass
class Timings:
    """Per-step figures of one solver (first call kept apart)."""

    name: str
    setup_s: float = 0.0
    first_call_s: float = 0.0
    step_s: list[float] = field(default_factory=list)
    solve_call_s: list[float] = field(default_factory=list)
    solver_s: list[float] = field(default_factory=list)
    du0: list[np.ndarray] = field(default_factory=list)  # per round: (steps, 4)
    failures: int = 0


def capture(steps: int) -> tuple[list[Problem], object]:
    """Run case 1 (AVPSMO-MPC) in closed loop; record the MPC's inputs per step."""
    path = REPO / "config" / "scenarios" / "rectangle.yaml"  # the file: no share-folder lookup needed
    scenario = load_scenario(str(path) if path.exists() else "rectangle")
    t_s, np_ = scenario.sample_time_s, scenario.mpc.prediction_horizon
    observer = make_observer("avpsmo", scenario.robot, scenario.observers["avpsmo"])
    tracker = TrackingController(scenario.mpc, scenario.robot, scenario.limits)
    plant = MecanumPlant(scenario.robot, scenario.plant, scenario.disturbance, scenario.initial_pose)
    applied = np.zeros(4)
    problems = []
    for k in range(steps):
        pose = plant.measure().pose
        estimate = observer.update(pose, applied, t_s)
        horizon = scenario.reference.horizon(k * t_s, np_, t_s)
        problems.append(Problem(tracker.state(pose), horizon, tracker.mpc.previous_torque.copy(),
                                tracker.nominal_wheel_speeds.copy()))
        applied = tracker.step(pose, horizon, estimate).wheel_command
        plant.step(applied, t_s)
    return problems, scenario


def unwrapped_reference(problem: Problem) -> np.ndarray:
    """The horizon with headings unwrapped next to the measured one, as ``mpc.step`` does."""
    ref = problem.horizon.copy()
    ref[:, 2] = problem.state[2] + wrap_angle(ref[:, 2] - problem.state[2])
    return ref


# ---------------------------------------------------------------------- ours
class Ours:
    name = "ours: OSQP, condensed QP updated in place"

    def __init__(self, config: MpcConfig, robot) -> None:
        self.mpc = ModelPredictiveController(config, robot)

    def step(self, problem: Problem) -> tuple[np.ndarray, float, float, float, bool]:
        self.mpc.previous_torque = problem.previous_torque.copy()
        start = time.perf_counter()
        result = self.mpc.step(problem.state, problem.horizon, problem.wheel_speeds)
        wall = time.perf_counter() - start
        return result.torque_rate, wall, wall, result.solve_time_s, result.solved


# --------------------------------------------------------------------- cvxpy
class CvxpyPeer:
    """One DPP Problem with Parameters, compiled once, warm-started."""

    def __init__(self, config: MpcConfig, robot, solver: str) -> None:
        import cvxpy as cp

        self.cp = cp
        np_, nc = config.prediction_horizon, config.control_horizon
        n = 4 * nc
        self.name = f"cvxpy {cp.__version__} + {solver} (DPP, warm start)"
        self.solver = solver
        self.nc = nc
        # Z and x_free come from our prediction matrices: the same G_k/H_k (semi-implicit or not).
        self.matrices = ModelPredictiveController(config, robot)
        self.sqrt_q = np.sqrt(np.tile(np.asarray(config.state_weights), np_))
        sqrt_p = np.sqrt(np.tile(np.asarray(config.input_rate_weights), nc))
        self.u_lo = np.tile(np.asarray(config.torque_min_n_m), nc)
        self.u_hi = np.tile(np.asarray(config.torque_max_n_m), nc)
        e_bar = np.kron(np.tril(np.ones((nc, nc))), np.eye(4))
        self.du = cp.Variable(n)
        self.z_scaled = cp.Parameter((6 * np_, n))  # sqrt(Q) Z
        self.offset = cp.Parameter(6 * np_)  # sqrt(Q) (x_free - r)
        self.lower = cp.Parameter(n)  # u_min - U_{k-1}
        self.upper = cp.Parameter(n)  # u_max - U_{k-1}
        objective = cp.sum_squares(self.z_scaled @ self.du + self.offset) + \
            cp.sum_squares(cp.multiply(sqrt_p, self.du))
        constraints = [
            e_bar @ self.du >= self.lower,
            e_bar @ self.du <= self.upper,
            self.du >= np.tile(np.asarray(config.torque_rate_min_n_m), nc),
            self.du <= np.tile(np.asarray(config.torque_rate_max_n_m), nc),
        ]
        self.problem = cp.Problem(cp.Minimize(objective), constraints)
        assert self.problem.is_dpp()
        if solver == "OSQP":
            self.options = dict(eps_abs=config.osqp_eps_abs, eps_rel=config.osqp_eps_rel, polish=False,
                                max_iter=config.osqp_max_iter, check_termination=5)
        else:
            self.options = {}

    def step(self, problem: Problem) -> tuple[np.ndarray, float, float, float, bool]:
        start = time.perf_counter()
        self.matrices.previous_torque = problem.previous_torque
        x_free, z = self.matrices.prediction_matrices(problem.state, problem.horizon, problem.wheel_speeds)
        ref = unwrapped_reference(problem)[1:].reshape(-1)
        self.z_scaled.value = self.sqrt_q[:, None] * z
        self.offset.value = self.sqrt_q * (x_free - ref)
        u_stack = np.tile(problem.previous_torque, self.nc)
        self.lower.value = self.u_lo - u_stack
        self.upper.value = self.u_hi - u_stack
        solve_start = time.perf_counter()
        self.problem.solve(solver=self.solver, warm_start=True, verbose=False, **self.options)
        end = time.perf_counter()
        ok = self.problem.status == self.cp.OPTIMAL and self.du.value is not None
        du0 = np.asarray(self.du.value[:4]) if ok else np.full(4, np.nan)
        solver_time = self.problem.solver_stats.solve_time
        return du0, end - start, end - solve_start, float(solver_time or np.nan), ok


# -------------------------------------------------------------------- do-mpc
@contextlib.contextmanager
def quiet_stdout():
    """Silence C-level stdout (qpOASES prints a banner when created and on its first call)."""
    sys.stdout.flush()
    saved = os.dup(1)
    with open(os.devnull, "w") as devnull:
        os.dup2(devnull.fileno(), 1)
        try:
            yield
        finally:
            sys.stdout.flush()
            os.dup2(saved, 1)
            os.close(saved)


class DoMpcPeer:
    """do-mpc MPC on the same LTV prediction model; du is the input, u_prev a state.

    ``qp_solver=None``: do-mpc as shipped (IPOPT, its only NLP solver). A name
    (``"qpoases"``): the NLP do-mpc built (``mpc.nlp``) is handed to casadi's
    ``qpsol`` and replaces ``mpc.S``; everything else (make_step, warm start,
    data storage) is do-mpc's. That swap is ours, not a do-mpc setting.
    """

    def __init__(self, config: MpcConfig, robot, qp_solver: str | None = None) -> None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # do-mpc warns about optional features (ONNX, opcua, torch)
            import do_mpc
        import casadi

        try:  # do-mpc calls numpy functions on casadi DMs: keep casadi's legacy behaviour, silently
            casadi.GlobalOptions.setNumpyMode(-1)
        except AttributeError:
            pass
        self.dynamics = ModelPredictiveController(config, robot).dynamics
        np_, nc, t = config.prediction_horizon, config.control_horizon, config.sample_time_s
        self.np, self.t = np_, t
        solver = "IPOPT (MUMPS)" if qp_solver is None else f"NLP -> casadi qpsol {qp_solver}"
        self.name = f"do-mpc {do_mpc.__version__} + {solver}"
        self._quiet_first_call = qp_solver is not None

        model = do_mpc.model.Model("discrete", "SX")
        pos = model.set_variable("_x", "pos", (3, 1))
        vel = model.set_variable("_x", "vel", (3, 1))
        u_prev = model.set_variable("_x", "u_prev", (4, 1))
        du = model.set_variable("_u", "du", (4, 1))
        g22 = model.set_variable("_tvp", "g22", (3, 3))
        h2 = model.set_variable("_tvp", "h2", (3, 4))
        ref = model.set_variable("_tvp", "ref", (6, 1))
        u = u_prev + du
        vel_next = g22 @ vel + h2 @ u
        pos_next = pos + t * vel_next if config.semi_implicit else pos + t * vel
        model.set_rhs("pos", pos_next)
        model.set_rhs("vel", vel_next)
        model.set_rhs("u_prev", u)
        model.setup()

        mpc = do_mpc.controller.MPC(model)
        mpc.settings.n_horizon = np_
        mpc.settings.t_step = t
        mpc.settings.store_full_solution = False
        mpc.settings.supress_ipopt_output()
        mpc.settings.nlpsol_opts["record_time"] = True  # t_wall_total in solver_stats despite print_time off
        q = casadi.DM(np.diag(config.state_weights))
        p = casadi.DM(np.diag(config.input_rate_weights))
        err = casadi.vertcat(pos, vel) - ref
        # lterm at stage k costs x_k (stage 0: a constant) and du_k; mterm costs x_Np.
        mpc.set_objective(mterm=err.T @ q @ err, lterm=err.T @ q @ err + du.T @ p @ du)
        mpc.set_rterm(du=0.0)  # du is the input: no penalty on its changes (|du|_P^2 is in lterm)
        mpc.bounds["lower", "_u", "du"] = np.asarray(config.torque_rate_min_n_m)
        mpc.bounds["upper", "_u", "du"] = np.asarray(config.torque_rate_max_n_m)
        # u_prev at stages 1..Np is u_{k..k+Np-1}: |u| <= 6 (do-mpc leaves the initial state unbounded).
        mpc.bounds["lower", "_x", "u_prev"] = np.asarray(config.torque_min_n_m)
        mpc.bounds["upper", "_x", "u_prev"] = np.asarray(config.torque_max_n_m)
        self.tvp = mpc.get_tvp_template()
        mpc.set_tvp_fun(lambda t_now: self.tvp)
        mpc.setup()
        for k in range(nc, np_):  # control horizon: du_k = 0 for k >= Nc
            mpc.lb_opt_x["_u", k, 0] = np.zeros(4)
            mpc.ub_opt_x["_u", k, 0] = np.zeros(4)
        if qp_solver is not None:
            with quiet_stdout():
                mpc.S = casadi.qpsol("S", qp_solver, mpc.nlp,
                                     {"printLevel": "none", "record_time": True, "error_on_fail": False})
        mpc.x0 = np.zeros(10)
        mpc.set_initial_guess()
        self.mpc = mpc
        # The tvp values go in as one vector (entry-wise assignment costs ~0.7 ms per step); check the
        # layout this assumes (per stage: g22, h2 column-major, then ref) against entry-wise assignment.
        self._casadi = casadi
        rng = np.random.default_rng(1)
        g, h, r = rng.normal(size=(np_ + 1, 3, 3)), rng.normal(size=(np_ + 1, 3, 4)), rng.normal(size=(np_ + 1, 6))
        for k in range(np_ + 1):
            self.tvp["_tvp", k, "g22"], self.tvp["_tvp", k, "h2"], self.tvp["_tvp", k, "ref"] = g[k], h[k], r[k]
        self._fast_tvp = np.array_equal(np.asarray(self.tvp.cat).reshape(-1), self._flat_tvp(g, h, r))

    @staticmethod
    def _flat_tvp(g: np.ndarray, h: np.ndarray, r: np.ndarray) -> np.ndarray:
        return np.concatenate([g.transpose(0, 2, 1).reshape(len(g), -1),
                               h.transpose(0, 2, 1).reshape(len(h), -1), r], axis=1).reshape(-1)

    def step(self, problem: Problem) -> tuple[np.ndarray, float, float, float, bool]:
        start = time.perf_counter()
        state = problem.state
        ref = unwrapped_reference(problem)
        # Linearisation points as ours: measured heading for stage 0, the reference after.
        phis = np.concatenate([[state[2]], problem.horizon[1:self.np, 2]])
        phi_dots = np.concatenate([[state[5]], problem.horizon[1:self.np, 5]])
        g22s, h2s = self.dynamics.velocity_blocks(phis, phi_dots, self.t)
        # Stage Np carries only the terminal reference; its G/H are unused (repeat the last).
        g22s, h2s = np.concatenate([g22s, g22s[-1:]]), np.concatenate([h2s, h2s[-1:]])
        if self._fast_tvp:
            self.tvp.master = self._casadi.DM(self._flat_tvp(g22s, h2s, ref))
        else:
            for k in range(self.np + 1):
                self.tvp["_tvp", k, "g22"], self.tvp["_tvp", k, "h2"], self.tvp["_tvp", k, "ref"] = \
                    g22s[k], h2s[k], ref[k]
        x0 = np.concatenate([state, problem.previous_torque]).reshape(-1, 1)
        solve_start = time.perf_counter()
        if self._quiet_first_call:
            self._quiet_first_call = False
            with quiet_stdout():
                du0 = self.mpc.make_step(x0)
        else:
            du0 = self.mpc.make_step(x0)
        end = time.perf_counter()
        stats = self.mpc.solver_stats
        ok = bool(stats.get("success", False))
        return np.asarray(du0).reshape(-1), end - start, end - solve_start, float(stats["t_wall_total"]), ok


# -------------------------------------------------------------------- report
def percentile(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q))


def build(factory) -> tuple[object, float]:
    started = time.perf_counter()
    solver = factory()
    return solver, time.perf_counter() - started


def record(timing: Timings, k: int, outcome: tuple, round_du0: list[np.ndarray]) -> None:
    du0, step_s, call_s, solver_s, ok = outcome
    timing.failures += 0 if ok else 1
    round_du0.append(du0)
    if k == 0:  # set-up / compilation happens here: reported apart
        timing.first_call_s = timing.first_call_s or step_s
        return
    timing.step_s.append(step_s)
    timing.solve_call_s.append(call_s)
    timing.solver_s.append(solver_s)


def run(problems: list[Problem], factories: list, rounds: int, interleave: bool) -> list[Timings]:
    """Every problem to every solver, a fresh instance per round; the first call of each kept apart.

    Default: each solver replays the whole sequence in its own pass (as one controller in its
    process would), rounds alternating the order of the solvers so that a drift of the machine's
    load does not favour one. ``interleave``: all solvers step by step instead.
    """
    timings: dict[int, Timings] = {}
    for r in range(rounds):
        order = list(range(len(factories)))
        if r % 2:
            order.reverse()
        du0: dict[int, list[np.ndarray]] = {i: [] for i in order}
        for group in [order] if interleave else [[i] for i in order]:
            built = {i: build(factories[i]) for i in group}
            for i, (solver, setup_s) in built.items():
                timings.setdefault(i, Timings(solver.name, setup_s=setup_s))
            for k, problem in enumerate(problems):
                for i in group:
                    record(timings[i], k, built[i][0].step(problem), du0[i])
            del built
        for i in order:
            timings[i].du0.append(np.asarray(du0[i]))
    return [timings[i] for i in range(len(factories))]


def print_table(title: str, timings: list[Timings], attr: str, ours_attr: str) -> None:
    ours = getattr(timings[0], ours_attr)
    ours_median, ours_p99 = statistics.median(ours), percentile(ours, 99)
    print(title)
    print(f"  {'solver':<46} {'median':>8} {'p99':>8}   {'peer/ours: median':>17} {'p99':>7}")
    for timing in timings:
        values = getattr(timing, attr)
        median, p99 = statistics.median(values), percentile(values, 99)
        ratio = "" if timing is timings[0] else f"{median / ours_median:17.1f}x {p99 / ours_p99:6.1f}x"
        print(f"  {timing.name:<46} {median * 1e3:8.3f} {p99 * 1e3:8.3f}   {ratio}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=400, help="closed-loop case-1 steps captured and replayed")
    parser.add_argument("--rounds", type=int, default=2, help="passes over the sequence per solver (fresh instances)")
    parser.add_argument("--interleave", action="store_true",
                        help="call all solvers step by step instead of one pass each (cold caches for everyone)")
    args = parser.parse_args()
    wall_start = time.perf_counter()
    print(f"machine: {os.cpu_count()} cores ({platform.machine()}, {platform.platform()}), "
          f"Python {sys.version.split()[0]}, {datetime.datetime.now().astimezone().isoformat(timespec='seconds')}, "
          f"load average {os.getloadavg()[0]:.2f}")
    problems, scenario = capture(args.steps)
    config = scenario.mpc
    print(f"problems: case 1 (rectangle, AVPSMO-MPC), {len(problems)} consecutive closed-loop steps, "
          f"Np = {config.prediction_horizon}, Nc = {config.control_horizon}, "
          f"{'semi-implicit' if config.semi_implicit else 'forward'} Euler")

    factories = [lambda: Ours(config, scenario.robot)]
    try:
        import cvxpy as cp

        for backend in ("OSQP", "CLARABEL"):
            if backend in cp.installed_solvers():
                factories.append(lambda backend=backend: CvxpyPeer(config, scenario.robot, backend))
            else:
                print(f"cvxpy: {backend} not installed, skipped")
    except ImportError:
        print("cvxpy not installed: skipped (scripts/setup.sh bench installs the peers)")
    try:
        import casadi

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # do-mpc warns about optional features (ONNX, opcua, torch)
            import do_mpc  # noqa: F401

        factories.append(lambda: DoMpcPeer(config, scenario.robot))
        if casadi.has_conic("qpoases"):
            factories.append(lambda: DoMpcPeer(config, scenario.robot, "qpoases"))
    except ImportError:
        print("do-mpc not installed: skipped (scripts/setup.sh bench installs the peers)")
    timings = run(problems, factories, args.rounds, args.interleave)
    print()
    print_table("whole step [ms] (ours: mpc.step = matrices + QP update + OSQP; cvxpy: the same matrices + "
                "Parameter values + problem.solve; do-mpc: G/H + tvp values + make_step)",
                timings, "step_s", "step_s")
    print_table("solve call [ms] (cvxpy: problem.solve; do-mpc: make_step) against ours' whole mpc.step",
                timings, "solve_call_s", "step_s")
    print_table("solver's own time [ms] (OSQP info.solve_time; cvxpy solver_stats.solve_time; casadi "
                "t_wall_total)", timings, "solver_s", "solver_s")
    print(f"({args.rounds} x {len(problems) - 1} steps per solver, "
          f"{'interleaved step by step' if args.interleave else 'one pass per solver and round'}; "
          f"the first call of every pass is left out)")
    print()
    ours_du = timings[0].du0[0]
    print("set-up, first call (round 1) and agreement of du_0 over all steps and rounds:")
    for timing in timings:
        line = (f"  {timing.name:<46} set-up {timing.setup_s * 1e3:6.1f} ms, first call "
                f"{timing.first_call_s * 1e3:5.1f} ms, failures {timing.failures}")
        if timing is not timings[0]:
            worst = max(float(np.nanmax(np.abs(du0 - ours_du))) for du0 in timing.du0)
            line += f", max |du_0 - ours| = {worst:.1e} N m"
        print(line)
    print("  (target <= 1e-5 N m)")
    interior = [t for t in timings if "CLARABEL" in t.name or "IPOPT" in t.name]
    if len(interior) == 2:
        diff = np.abs(interior[0].du0[0] - interior[1].du0[0])
        print(f"  Clarabel against IPOPT (two interior-point peers): max {np.nanmax(diff):.1e} N m")
    active = int(np.sum(np.isclose(np.abs(ours_du), 0.5, atol=1e-6).any(axis=1)))
    print(f"  steps whose du_0 has a |du| <= 0.5 bound active: {active} of {len(problems)}")
    print(f"total wall time of this benchmark: {time.perf_counter() - wall_start:.1f} s "
          f"(load average now {os.getloadavg()[0]:.2f}; p99 is sensitive to other processes on the cores)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
