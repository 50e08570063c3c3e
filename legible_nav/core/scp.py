"""
One agent's ideal and follower problems by sequential convex programming (SCP).

Each SCP iteration linearises the dynamics and collision constraints about the previous
iterate and solves one QP (``qp.TrajectoryQP``). The inconvenience budget c(tau) <= b is a
convex quadratic that OSQP cannot take directly; within one SCP iteration (one fixed
linearisation) it is kept exactly by SQP on that one constraint: a linearised budget row plus
the multiplier-weighted Hessian of c in the objective, re-linearised at each answer until the
answer stops moving and meets the true budget (to ``CONVERGED_BUDGET``). The fixed point is the
KKT point of the convex QCQP at that linearisation (checked against Clarabel/ECOS in tests).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Sequence

from legible_nav.core import dynamics
from legible_nav.core.datatypes import QPStat, SOLVED_STATUSES
from legible_nav.core.inconvenience import convenience, goal_vector
from legible_nav.core.obstacles import rows_at, rows_at_many, StaticRows
from legible_nav.core.osqp_session import TIME_LIMIT_STATUS
from legible_nav.core.params import AgentCost, Limits, SolverSettings
from legible_nav.core.qp import QPSolution, TrajectoryQP
from legible_nav.core.qp_cache import ShapeCache
from legible_nav.core.qp_layout import QPShape
import numpy as np


# Budget multipliers below this are OSQP round-off (an inactive budget row).
MULTIPLIER_ZERO = 1e-6
# Collision-row screening (AgentOptimizer._solve_screened): from this many other agents on,
# agents farther than the collision radius plus a screening distance (m) from the
# linearisation point at every step are left out of the QP and checked afterwards. The
# check puts back whoever the answer comes too close to, so the distance decides only the
# cost (and the answer to OSQP's tolerance): among 20 people SCREEN_DISTANCE kept nearly
# everyone in every QP; a planner with a deadline screens at REAL_TIME_SCREEN_DISTANCE, the
# few a plan can reach in one SCP iteration (docs/performance.md, deviation #95).
SCREEN_MIN_AGENTS = 4
SCREEN_DISTANCE = 3.0
REAL_TIME_SCREEN_DISTANCE = 0.5
SCREEN_SIZES = (0, 1, 2, 3, 4, 6, 8, 12, 16, 24, 32)
# The SQP on the budget has settled when its answer is this close (m) to the QCQP's.
SETTLED_PLAN = 1e-4
# Relative budget excess at which the SQP on the budget stops: well inside the 1 % the
# planner promises for its returned plans.
CONVERGED_BUDGET = 1e-4
# The speed (m/s) at least at which the guess turns toward a goal behind the agent. At rest
# the position does not depend on the heading to first order, so without a trust region
# (OC, vIBR: beta = 0) the QP linearised there never turns, and zero controls is a local
# minimum it stays in. 0.2 m/s was the least that turned OC around from rest (goal 5 m
# behind); 0.3 for margin.
TURN_GUESS_SPEED = 0.3
# With ``warm_ideals`` the ideal problems' SCP ends once an iteration moves no agent's
# planned positions more than this (m) from where it linearised: a modelled agent's ideal,
# started at its last one, is then settled after one or two iterations (docs/deviations.md
# #99).
IDEAL_SETTLED = 0.01


@dataclass
class Trajectory:
    """A plan: states x_0..x_N and controls u_0..u_{N-1}."""

    states: np.ndarray
    controls: np.ndarray
    max_slack: float = 0.0
    ok: bool = True


@dataclass
class SolveLog:
    """The QP solves one agent made, for the diagnostics."""

    stats: list[QPStat] = field(default_factory=list)


def _largest(values: np.ndarray) -> float:
    """Return the largest entry, at least 0 (0 for no entries)."""
    return max(float(values.max()), 0.0) if values.size else 0.0


def _record(log: SolveLog | None, agent: str, kind: str, sol: QPSolution) -> None:
    """Add one OSQP solve to the log (if any)."""
    if log is not None:
        log.stats.append(QPStat(agent, kind, sol.status, sol.iterations, sol.solve_ms))


def _moved(states: np.ndarray, linearised: np.ndarray) -> float:
    """Return how far (m, largest coordinate) any planned position moved from linearised."""
    return float(np.max(np.abs(states[..., :2] - linearised[..., :2])))


def _ideal_plan(sol: QPSolution) -> Trajectory:
    """Return the iterate of a solved ideal QP: its plan, with its largest wall slack."""
    return Trajectory(sol.states, sol.controls, max_slack=_largest(sol.wall_slack))


def goal_heading_near(goal: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """
    [gx, gy, heading] with the heading unwrapped to lie within pi of x0's heading.

    The planner never wraps theta (nothing penalises it but the budget's goal term), so the
    goal heading is moved by whole turns next to the current heading.
    """
    goal = np.asarray(goal, float)
    if goal.size < 3 or not math.isfinite(goal[2]):
        heading = math.atan2(goal[1] - x0[1], goal[0] - x0[0])
    else:
        heading = float(goal[2])
    heading = x0[2] + float(dynamics.wrap_angle(heading - x0[2]))
    return np.array([goal[0], goal[1], heading])


def shifted_guess(previous: Trajectory, x0: np.ndarray, dt: float) -> Trajectory:
    """
    Return the previous step's plan one step on.

    Its controls from the second, then zero, rolled out exactly from the measured state x0
    (controls need no change of frame).
    """
    controls = np.vstack([previous.controls[1:], np.zeros((1, 2))])
    return Trajectory(dynamics.rollout(x0, controls, dt), controls)


def straight_line_guess(x0: np.ndarray, goal: np.ndarray, horizon: int, dt: float,
                        omega_max: float = Limits.omega_max) -> Trajectory:
    """
    Heading toward the goal at the current speed, zero controls, exact rollout.

    With zero controls the exact step is a straight line at constant speed, so the rollout
    is written in closed form (the same numbers as dynamics.rollout, without its loop).
    A goal behind the agent (more than pi/2 off its heading) and farther than the turning
    guess travels is turned to instead (``_turning_guess``).
    """
    heading = math.atan2(goal[1] - x0[1], goal[0] - x0[0])
    turn = float(dynamics.wrap_angle(heading - x0[2]))
    speed = float(x0[3])
    creep = max(speed, TURN_GUESS_SPEED)
    if abs(turn) > math.pi / 2 and \
            math.hypot(goal[0] - x0[0], goal[1] - x0[1]) > creep * horizon * dt:
        return _turning_guess(x0, turn, creep, horizon, dt, omega_max)
    heading = x0[2] + turn
    travel = (speed * dt) * np.arange(horizon + 1)
    states = np.empty((horizon + 1, 4))
    states[:, 0] = x0[0] + travel * math.cos(heading)
    states[:, 1] = x0[1] + travel * math.sin(heading)
    states[:, 2] = heading
    states[:, 3] = speed
    states[0] = x0      # the linearisation of step 0 is always about the measured state
    return Trajectory(states, np.zeros((horizon, 2)))


def _turning_guess(x0: np.ndarray, turn: float, speed: float, horizon: int, dt: float,
                   omega_max: float) -> Trajectory:
    """
    Turn by ``turn`` at up to omega_max, at ``speed`` throughout; exact rollout.

    Jumping straight to the goal heading, as the straight-line guess does, linearises at a
    heading the agent cannot have yet; this guess is a path it can drive, along which the
    position depends on the heading.
    """
    turned = np.minimum(np.arange(1, horizon + 1) * (omega_max * dt), abs(turn))
    controls = np.zeros((horizon, 2))
    controls[:, 0] = np.diff(turned, prepend=0.0) * (math.copysign(1.0, turn) / dt)
    states = dynamics.rollout(np.array([x0[0], x0[1], x0[2], speed]), controls, dt)
    states[0] = x0      # as above: step 0 about the measured state
    return Trajectory(states, controls)


class SideBySideIdeals:
    """
    Several agents' ideal problems (paper Problem 3) solved together, one QP per iteration.

    The ideal problems are independent, so each SCP iteration solves all of them as one
    block-diagonal QP (``TrajectoryQP`` with ``blocks``): one OSQP call and one pass of the
    QP's numpy for all agents instead of one each, the answers those of the separate QPs to
    OSQP's tolerance (docs/performance.md). Keeps one warm-started QP per shape.
    """

    def __init__(self, costs: Sequence[AgentCost], limits: Limits, horizon: int, dt: float,
                 settings: SolverSettings, wall_slack_weight: float) -> None:
        """``costs``: the first agent's cost, then the cost of every later agent."""
        self.costs = list(costs)
        counts = {c.ideal_iterations for c in self.costs}
        if len(counts) != 1:
            raise ValueError(f'ideal problems side by side take one number of SCP iterations, '
                             f'got {sorted(counts)}')
        self.iterations = counts.pop()
        self.limits = limits
        self.horizon = horizon
        self.dt = dt
        self.settings = settings
        self.wall_slack_weight = wall_slack_weight
        self._qps: dict[tuple[int, int], TrajectoryQP] = ShapeCache()

    def reset(self) -> None:
        """Drop warm starts (new episode)."""
        self._qps.clear()

    def solve(self, names: Sequence[str], x0: np.ndarray, goals: np.ndarray,
              walls: Sequence[np.ndarray | StaticRows], inits: Sequence[Trajectory],
              log: SolveLog | None = None, settled: float | None = None
              ) -> list[Trajectory] | None:
        """
        Every agent's ideal plan by ``self.iterations`` SCP iterations from ``inits``.

        x0 (B, 4), goals (B, 3), walls: each agent's (W, 3) rows or ``StaticRows`` (of one
        count W), in ``names`` order (B >= 2). settled: end after the first iteration that
        moves no agent's positions more than this (m); None: every iteration. None when a
        QP fails: the caller then solves each problem alone, so one agent's failure does
        not decide the others' plans.
        """
        n_agents = len(inits)
        n_walls = len(walls[0])
        key = (n_agents, n_walls)
        qp = self._qps.get(key)
        if qp is None:
            costs = self.costs[:1] + [self.costs[-1]] * (n_agents - 1)
            qp = TrajectoryQP(QPShape(self.horizon, 0, n_walls, False, n_agents),
                              costs, self.limits, self.dt, self.settings,
                              self.wall_slack_weight)
            self._qps[key] = qp
        states = np.stack([t.states for t in inits])
        controls = np.stack([t.controls for t in inits])
        label = ','.join(names)
        per_step = any(isinstance(w, StaticRows) for w in walls)
        rows = None if per_step else np.stack(walls)
        for it in range(self.iterations):
            if per_step:
                rows = np.stack([np.broadcast_to(r[:, None], (len(r), self.horizon, 3))
                                 if r.ndim == 2 else r for r in rows_at_many(walls, states)])
            # Among static obstacles an iteration before the last only moves the point the
            # next one linearises at (and re-chooses its rows) about: it is solved to the
            # looser early tolerance (deviation #53, docs/performance.md). Set at every
            # iteration, so a solve that failed early leaves no loose tolerance behind.
            # (with ``settled`` such an iteration may end the SCP: a settled ideal of the
            # early tolerance, deviation #99)
            early = per_step and it < self.iterations - 1
            qp.session.tolerance = self.settings.early_tolerance if early else None
            linearised = states
            states, controls, sols = qp.solve_blocks(x0, goals, states, controls, rows)
            _record(log, label, 'ideal', sols[0])    # (status and counts are the QP's)
            if sols[0].status not in SOLVED_STATUSES:
                return None
            if settled is not None and _moved(states, linearised) < settled:
                break
        return [_ideal_plan(sol) for sol in sols]


class SCPAgent:
    """
    The SCP schedule of one agent's ideal and follower problems, whatever solves each QP.

    Subclasses give one SCP iteration (``_ideal_iteration``, ``_follower_iteration``): the new
    iterate, or None when its solve failed. This package's OSQP optimiser and the CVXPY +
    ECOS reference planner (``reference_planner``) run this one schedule.
    """

    def __init__(self, name: str, cost: AgentCost, limits: Limits, horizon: int, dt: float,
                 settings: SolverSettings, wall_slack_weight: float) -> None:
        self.name = name
        self.cost = cost
        self.limits = limits
        self.horizon = horizon
        self.dt = dt
        self.settings = settings
        self.wall_slack_weight = wall_slack_weight
        self.budget_multiplier = 0.0
        # whether the last follower solve was stopped by the step's deadline (a subclass's)
        self.cut_by_deadline = False

    def reset(self) -> None:
        """Forget what carries over between MPC steps (new episode)."""
        self.budget_multiplier = 0.0

    def solve_ideal(self, x0: np.ndarray, goal: np.ndarray, walls: np.ndarray,
                    init: Trajectory, log: SolveLog | None = None,
                    iterations: int | None = None) -> Trajectory:
        """Paper Problem 3 by ``ideal_iterations`` SCP iterations from ``init``."""
        current = init
        for _ in range(iterations or self.cost.ideal_iterations):
            nxt = self._ideal_iteration(x0, goal, rows_at(walls, current.states), current,
                                        log)
            if nxt is None:
                return Trajectory(current.states, current.controls, ok=False)
            current = nxt
        return current

    def solve_follower(self, x0: np.ndarray, goal: np.ndarray, walls: np.ndarray,
                       others: np.ndarray, init: Trajectory, budget: float | None,
                       log: SolveLog | None = None, iterations: int | None = None,
                       radii: np.ndarray | None = None,
                       start_is_plan: bool = False) -> Trajectory:
        """
        Paper Problem 2 against the others' fixed plans ``others`` (M, N+1, 2).

        radii (M,): the collision radius against each of them (None: the cost's, for all).
        A solve the step's deadline stops (``cut_by_deadline``) returns its last SCP
        iterate, or ``init`` itself if ``start_is_plan`` (it is an answer to the others,
        e.g. the last IBR round's) and no iteration finished; else it fails.
        """
        if self.cost.slack_weight == 0.0:
            others = others[:0]    # free slack: the agent never avoids (unaware human)
        radii = self.collision_radii(len(others), radii)
        self.cut_by_deadline = False
        current = init
        for _ in range(iterations or self.cost.follower_iterations):
            nxt = self._follower_iteration(x0, goal, rows_at(walls, current.states), others,
                                           current, budget, log, radii)
            if nxt is None:
                if self.cut_by_deadline and (current is not init or start_is_plan):
                    return current
                return Trajectory(current.states, current.controls, ok=False)
            current = nxt
            if self.cut_by_deadline:
                break           # an SQP answer the deadline stopped: no further iteration
        return current

    def _ideal_iteration(self, x0: np.ndarray, goal: np.ndarray, walls: np.ndarray,
                         lin: Trajectory, log: SolveLog | None) -> Trajectory | None:
        raise NotImplementedError

    def collision_radii(self, n_others: int, radii: np.ndarray | None) -> np.ndarray:
        """Return (M,) collision radii: ``radii`` (its first M), or the cost's for each."""
        if radii is None:
            return np.full(n_others, self.cost.collision_radius)
        return np.asarray(radii, float)[:n_others]

    def _follower_iteration(self, x0: np.ndarray, goal: np.ndarray, walls: np.ndarray,
                            others: np.ndarray, lin: Trajectory, budget: float | None,
                            log: SolveLog | None, radii: np.ndarray) -> Trajectory | None:
        raise NotImplementedError


def _top_up(near: np.ndarray, order: np.ndarray, wanted: np.ndarray) -> None:
    """
    Put the agents ``wanted`` into ``near``, then the nearest left out up to a screen size.

    order: every agent, nearest first. The size is the next of SCREEN_SIZES at or above the
    count (all agents beyond the largest).
    """
    near[wanted] = True
    count = int(np.count_nonzero(near))
    size = next((k for k in SCREEN_SIZES if k >= count), len(near))
    if size > count:
        extra = order[~near[order]][:size - count]
        near[extra] = True


class AgentOptimizer(SCPAgent):
    """SCP solver for one agent on OSQP; keeps one warm-started QP per problem shape."""

    def __init__(self, name: str, cost: AgentCost, limits: Limits, horizon: int, dt: float,
                 settings: SolverSettings, wall_slack_weight: float) -> None:
        super().__init__(name, cost, limits, horizon, dt, settings, wall_slack_weight)
        self._qps: dict[tuple[str, int, int, bool], TrajectoryQP] = ShapeCache()
        self._no_others = np.zeros((0, horizon + 1, 2))
        # the OSQP tolerance of the next solves (None: the settings'; IBRSolver._round)
        self.tolerance: float | None = None
        # m beyond the collision radius within which other agents' rows are always in
        self.screen_distance = SCREEN_DISTANCE
        # when the follower solves must stop (a time.perf_counter() value; None: never;
        # IBRSolver.solve under a deadline) and how many QPs that stopped so far
        self.stop_at: float | None = None
        self.deadline_cuts = 0
        # the next follower QP runs to its end whatever stop_at says (the robot's first QP
        # of a step, which the step's plan needs)
        self.finish_next_qp = False

    def reset(self) -> None:
        """Drop warm starts (new episode)."""
        super().reset()
        self._qps.clear()

    def _qp(self, kind: str, n_others: int, n_walls: int, budget: bool) -> TrajectoryQP:
        # a plain tuple key: hashing a frozen dataclass costs more than a small QP's set-up
        # of values (this runs for every QP)
        key = (kind, n_others, n_walls, budget)
        qp = self._qps.get(key)
        if qp is None:
            qp = TrajectoryQP(QPShape(self.horizon, n_others, n_walls, budget), self.cost,
                              self.limits, self.dt, self.settings, self.wall_slack_weight)
            self._qps[key] = qp
        qp.session.tolerance = self.tolerance
        return qp

    def _follower_qp_solve(self, qp: TrajectoryQP, *args, **kwargs) -> QPSolution:
        """Solve a follower QP, stopping at stop_at unless it is the one to finish."""
        qp.session.stop_at = None if self.finish_next_qp else self.stop_at
        self.finish_next_qp = False
        return qp.solve(*args, **kwargs)

    def _stopped(self, sol: QPSolution) -> bool:
        """Say whether the deadline stopped this solve; count it."""
        if sol.status != TIME_LIMIT_STATUS:
            return False
        self.cut_by_deadline = True
        self.deadline_cuts += 1
        return True

    def _log(self, log: SolveLog | None, kind: str, sol: QPSolution) -> None:
        _record(log, self.name, kind, sol)

    def _ideal_iteration(self, x0: np.ndarray, goal: np.ndarray, walls: np.ndarray,
                         lin: Trajectory, log: SolveLog | None) -> Trajectory | None:
        qp = self._qp('ideal', 0, len(walls), False)
        sol = qp.solve(x0, goal, lin.states, lin.controls, self._no_others, walls)
        self._log(log, 'ideal', sol)
        return _ideal_plan(sol) if sol.status in SOLVED_STATUSES else None

    def _follower_iteration(self, x0: np.ndarray, goal: np.ndarray, walls: np.ndarray,
                            others: np.ndarray, lin: Trajectory, budget: float | None,
                            log: SolveLog | None, radii: np.ndarray) -> Trajectory | None:
        sol = self._solve_screened(x0, goal, walls, others, lin, budget, log, radii)
        if sol.status not in SOLVED_STATUSES:
            return None
        slack = max(_largest(sol.collision_slack), _largest(sol.wall_slack))
        return Trajectory(sol.states, sol.controls, max_slack=slack)

    def _solve_screened(self, x0, goal, walls, others, lin: Trajectory,
                        budget: float | None, log: SolveLog | None,
                        radii: np.ndarray) -> QPSolution:
        """
        One follower SCP iteration, with far agents' collision rows screened out.

        With many other agents most collision rows are far from binding, yet each costs
        OSQP time in every iteration. Agents farther than ``screen_distance`` beyond the
        collision radius from the linearisation point at every step are left out; the
        answer is then checked against every left-out row (linearised at the same point)
        and any agent whose row it violates is put back and the problem solved again. A
        relaxation's optimum that meets the dropped constraints is the full problem's
        optimum (the problem is convex), so the answer is the same, only faster.
        """
        with_budget = budget is not None
        n_all = len(others)
        if n_all < SCREEN_MIN_AGENTS:
            qp = self._qp('follower', n_all, len(walls), with_budget)
            return self._solve_with_budget(qp, x0, goal, walls, others, lin, budget, log,
                                           radii)
        own = lin.states[None, 1:, :2]
        diff = own - others[:, 1:, :]
        dist2 = np.einsum('mtk,mtk->mt', diff, diff)
        closest = dist2.min(axis=1)
        reach = radii + self.screen_distance
        # The near agents, topped up with the next nearest to a size of SCREEN_SIZES: fewer
        # distinct QP shapes (each new one costs an OSQP set-up and a cold start); the
        # extra agents' rows are real constraints, so the answer is unchanged.
        order = np.argsort(closest, kind='stable')
        near = np.zeros(n_all, bool)
        _top_up(near, order, np.flatnonzero(closest < reach * reach))
        r2 = radii * radii
        while True:
            sub = others[near]
            qp = self._qp('follower', len(sub), len(walls), with_budget)
            sol = self._solve_with_budget(qp, x0, goal, walls, sub, lin, budget, log,
                                          radii[near])
            if sol.status not in SOLVED_STATUSES or near.all():
                return sol
            # the left-out rows at the answer: |d|^2 + 2 d . (p - p_bar) - r^2 >= 0
            far = ~near
            step = (sol.states[1:, :2] - lin.states[1:, :2])[None]
            d = diff[far]
            rows = dist2[far] + 2.0 * np.einsum('mtk,mtk->mt', d, np.broadcast_to(
                step, d.shape)) - r2[far, None]
            violated = np.flatnonzero(far)[(rows < 0.0).any(axis=1)]
            if not len(violated):
                return sol
            # (topped up again: the QP of the next size up is likely warm from a past step)
            _top_up(near, order, violated)

    def _multiplier_settled(self, qp: TrajectoryQP, sol: QPSolution, point: np.ndarray,
                            lam: float, new_lam: float) -> bool:
        """
        Tell whether the SQP answer is the QCQP's KKT point to SETTLED_PLAN, though it moved.

        The QP at (point, lam) has the QCQP's stationarity condition at its answer x except
        for the gradient term (new_lam - lam) H (x - point); the objective is at least
        2 beta strongly convex, so x is within |that| / (2 beta) of the KKT point of the
        QCQP (with the budget c(x), which the caller checks). This stops the SQP one QP
        earlier whenever the multiplier carried over from the last solve was right.
        """
        beta = self.cost.trust_weight
        if beta <= 0.0:
            return False
        delta = (sol.states[1:] - point[1:]).ravel()
        residual = abs(new_lam - lam) * float(np.linalg.norm(qp.hess_dense @ delta))
        return residual <= 2.0 * beta * SETTLED_PLAN

    def _solve_with_budget(self, qp: TrajectoryQP, x0, goal, walls, others,
                           lin: Trajectory, budget: float | None,
                           log: SolveLog | None, radii: np.ndarray) -> QPSolution:
        """One SCP iteration; with a budget, SQP on the budget until it holds exactly."""
        if budget is None:
            sol = self._follower_qp_solve(qp, x0, goal, lin.states, lin.controls, others,
                                          walls, radii=radii)
            self._log(log, 'follower', sol)
            self._stopped(sol)
            return sol
        s = self.settings
        g4 = goal_vector(goal)
        weights = self.cost.inconvenience_weights
        point = lin.states
        lam = self.budget_multiplier
        scale = max(budget, 1e-9)
        sol = None
        soft = False
        for _ in range(s.budget_iterations):
            solved = sol
            sol = self._follower_qp_solve(
                qp, x0, goal, lin.states, lin.controls, others, walls, budget=budget,
                budget_lin=point, budget_multiplier=lam, soft_budget=soft, radii=radii)
            self._log(log, 'follower', sol)
            stopped = self._stopped(sol)
            if sol.status not in SOLVED_STATUSES and not soft and not stopped:
                # A budget the linearised problem cannot meet: let its exact-penalty slack
                # take up the excess from now on (qp.BUDGET_SLACK_PENALTY).
                soft = True
                sol = self._follower_qp_solve(
                    qp, x0, goal, lin.states, lin.controls, others, walls, budget=budget,
                    budget_lin=point, budget_multiplier=lam, soft_budget=True, radii=radii)
                self._log(log, 'follower', sol)
                stopped = self._stopped(sol)
            if stopped:
                # the last correction's answer (its budget as linearised at the point
                # before), if there was one
                if solved is None:
                    return sol
                sol = solved
                break
            if sol.status not in SOLVED_STATUSES:
                self.budget_multiplier = 0.0
                return sol
            value = convenience(sol.states, g4, weights)
            moved = float(np.abs(sol.states[1:, :2] - point[1:, :2]).max())
            new_lam = sol.budget_dual if sol.budget_dual > MULTIPLIER_ZERO else 0.0
            # Done when the true budget holds (to CONVERGED_BUDGET) and
            # either the budget is inactive (no multiplier before or after) or the SQP
            # iterate has settled (plan moved < 0.1 mm): then it is the QCQP's KKT point.
            # (A hard budget's slack is fixed at 0 only to OSQP's tolerance: only a soft one's
            # slack says the linearised budget cannot be met.)
            holds = (value <= budget + CONVERGED_BUDGET * scale
                     or (soft and sol.budget_slack > 1e-6))
            if holds and ((new_lam == 0.0 and lam == 0.0) or moved < SETTLED_PLAN
                          or self._multiplier_settled(qp, sol, point, lam, new_lam)):
                break
            point, lam = sol.states, new_lam
        self.budget_multiplier = sol.budget_dual
        return sol
