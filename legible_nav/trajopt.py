"""One agent's ideal and follower problems by sequential convex programming (SCP).

Each SCP iteration linearises the dynamics and collision constraints about the previous
iterate and solves one QP (``qp.TrajectoryQP``). The inconvenience budget c(tau) <= b is a
convex quadratic that OSQP cannot take directly; within one SCP iteration (one fixed
linearisation) it is kept exactly by SQP on that one constraint: a linearised budget row plus
the multiplier-weighted Hessian of c in the objective, re-linearised at each answer until the
answer stops moving and meets the true budget to ``budget_tolerance``. The fixed point is the
KKT point of the convex QCQP at that linearisation (checked against Clarabel/ECOS in tests).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from legible_nav import dynamics
from legible_nav.interfaces import QPStat
from legible_nav.params import AgentCost, Limits, SolverSettings
from legible_nav.qp import QPShape, QPSolution, TrajectoryQP, convenience

OK_STATUSES = ('solved', 'solved inaccurate')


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


def goal_heading_near(goal: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """[gx, gy, heading] with the heading unwrapped to lie within pi of x0's heading.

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


def straight_line_guess(x0: np.ndarray, goal: np.ndarray, horizon: int, dt: float
                        ) -> Trajectory:
    """Heading toward the goal at the current speed, zero controls, exact rollout."""
    heading = math.atan2(goal[1] - x0[1], goal[0] - x0[0])
    heading = x0[2] + float(dynamics.wrap_angle(heading - x0[2]))
    start = np.array([x0[0], x0[1], heading, x0[3]])
    controls = np.zeros((horizon, 2))
    states = dynamics.rollout(start, controls, dt)
    states[0] = x0      # the linearisation of step 0 is always about the measured state
    return Trajectory(states, controls)


class AgentOptimizer:
    """SCP solver for one agent; keeps one warm-started QP per problem shape."""

    def __init__(self, name: str, cost: AgentCost, limits: Limits, horizon: int, dt: float,
                 settings: SolverSettings, wall_slack_weight: float) -> None:
        self.name = name
        self.cost = cost
        self.limits = limits
        self.horizon = horizon
        self.dt = dt
        self.settings = settings
        self.wall_slack_weight = wall_slack_weight
        self._qps: dict[tuple[str, QPShape], TrajectoryQP] = {}
        self.budget_multiplier = 0.0

    def reset(self) -> None:
        """Drop warm starts (new episode)."""
        self._qps.clear()
        self.budget_multiplier = 0.0

    def _qp(self, kind: str, shape: QPShape) -> TrajectoryQP:
        key = (kind, shape)
        qp = self._qps.get(key)
        if qp is None:
            qp = TrajectoryQP(shape, self.cost, self.limits, self.dt, self.settings,
                              self.wall_slack_weight)
            self._qps[key] = qp
        return qp

    def _log(self, log: SolveLog | None, kind: str, sol: QPSolution) -> None:
        if log is not None:
            log.stats.append(QPStat(self.name, kind, sol.status, sol.iterations, sol.solve_ms))

    def solve_ideal(self, x0: np.ndarray, goal: np.ndarray, walls: np.ndarray,
                    init: Trajectory, log: SolveLog | None = None,
                    iterations: int | None = None) -> Trajectory:
        """Paper Problem 3 by ``ideal_iterations`` SCP iterations from ``init``."""
        shape = QPShape(self.horizon, 0, len(walls), False)
        qp = self._qp('ideal', shape)
        current = init
        empty = np.zeros((0, self.horizon + 1, 2))
        for _ in range(iterations or self.cost.ideal_iterations):
            sol = qp.solve(x0, goal, current.states, current.controls, empty, walls)
            self._log(log, 'ideal', sol)
            if sol.status not in OK_STATUSES:
                return Trajectory(current.states, current.controls, ok=False)
            current = Trajectory(sol.states, sol.controls,
                                 max_slack=float(np.max(sol.wall_slack, initial=0.0)))
        return current

    def solve_follower(self, x0: np.ndarray, goal: np.ndarray, walls: np.ndarray,
                       others: np.ndarray, init: Trajectory, budget: float | None,
                       log: SolveLog | None = None, iterations: int | None = None
                       ) -> Trajectory:
        """Paper Problem 2 against the others' fixed plans ``others`` (M, N+1, 2)."""
        if self.cost.slack_weight == 0.0:
            others = others[:0]    # free slack: the agent never avoids (unaware human)
        with_budget = budget is not None
        shape = QPShape(self.horizon, len(others), len(walls), with_budget)
        qp = self._qp('follower', shape)
        current = init
        for _ in range(iterations or self.cost.follower_iterations):
            sol = self._solve_with_budget(qp, x0, goal, walls, others, current, budget, log)
            if sol.status not in OK_STATUSES:
                return Trajectory(current.states, current.controls, ok=False)
            slack = max(float(np.max(sol.collision_slack, initial=0.0)),
                        float(np.max(sol.wall_slack, initial=0.0)))
            current = Trajectory(sol.states, sol.controls, max_slack=slack)
        return current

    def _solve_with_budget(self, qp: TrajectoryQP, x0, goal, walls, others,
                           lin: Trajectory, budget: float | None,
                           log: SolveLog | None) -> QPSolution:
        """One SCP iteration; with a budget, SQP on the budget until it holds exactly."""
        if budget is None:
            sol = qp.solve(x0, goal, lin.states, lin.controls, others, walls)
            self._log(log, 'follower', sol)
            return sol
        s = self.settings
        g4 = np.array([goal[0], goal[1], goal[2], 0.0])
        weights = self.cost.inconvenience_weights
        point = lin.states
        lam = self.budget_multiplier
        bound_tol = s.budget_tolerance * max(budget, 1e-9)
        sol = None
        for _ in range(s.budget_iterations):
            sol = qp.solve(x0, goal, lin.states, lin.controls, others, walls, budget=budget,
                           budget_lin=point, budget_multiplier=lam)
            self._log(log, 'follower', sol)
            if sol.status not in OK_STATUSES:
                self.budget_multiplier = 0.0
                return sol
            value = convenience(sol.states, g4, weights)
            moved = float(np.max(np.abs(sol.states[1:, :2] - point[1:, :2])))
            new_lam = sol.budget_dual
            # Stop when the true budget holds and either it is slack at the unconstrained
            # optimum or the SQP iterate has settled (plan moved < 0.1 mm).
            holds = value <= budget + bound_tol or sol.budget_slack > 1e-6
            if holds and ((new_lam == 0.0 and lam == 0.0) or moved < 1e-4):
                break
            point, lam = sol.states, new_lam
        self.budget_multiplier = sol.budget_dual
        return sol
