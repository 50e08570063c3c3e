"""
The planner facade: measured states in, the first command and the plans out.

``Planner`` serves the robot (method presets ``ours``, ``oc``, ``vibr``) and, seen from the
other side, every simulated human that plans (human presets). It validates its input, runs
IBR, and when a solve fails falls back to the previous plan shifted by one step, or else
brakes within the limits.
"""

from __future__ import annotations

import time

from legible_nav.core import dynamics
from legible_nav.core.conditioning import (check_finite, FarAgents, leave_out_far_agents,
                                           PlanningFrame, validate_observation)
from legible_nav.core.datatypes import (Observation, PlanDiagnostics, PlanResult,
                                        SOLVED_STATUSES)
from legible_nav.core.deadline import Deadline
from legible_nav.core.ibr import IBRProblem, IBRResult, IBRSolver, screen_distance
from legible_nav.core.obstacles import StaticObstacles, StaticRows
from legible_nav.core.params import Limits, method_preset, PlannerParams
from legible_nav.core.prediction import (constant_velocity_positions, constant_velocity_states,
                                         inferred_goal)
from legible_nav.core.qp import wall_rows
from legible_nav.core.safety import (Bodies, braking_controls, CommandGuard, people_now,
                                     people_who_may_stop, people_who_may_turn_back,
                                     SafetyLayer)
from legible_nav.core.scp import goal_heading_near, Trajectory
import numpy as np


# Beyond the collision radius and both agents' travel over the horizon, this margin (m)
# more before an agent is left out of the plan: it cannot come into reach in this step,
# and the margin keeps it in for the next ones.
INTERACTION_MARGIN = 5.0
# A measured speed this far (m/s) or less outside the limits is round-off (of the QP's speed
# bounds, or of a simulated human's noise), not worth a message.
SPEED_TOLERANCE = 1e-3


# m between the samples of a static obstacle's edges that the command guard checks
GUARD_SPACING = 0.02


def goal_blocked(static: StaticObstacles, goal: np.ndarray, clearance: float) -> str:
    """Say why the goal cannot be reached among static obstacles ('' when it can be)."""
    if not len(static):
        return ''
    gap = float(static.distance(goal[None, :2])[0])
    if gap >= clearance:
        return ''
    where = 'inside an obstacle' if gap < 0 else \
        f'{gap:.2f} m from an obstacle surface, within the robot clearance {clearance:g} m'
    return f'goal blocked: the goal is {where}; the robot stops as close as it can'


def interaction_reach(params: PlannerParams) -> tuple[float, float, float]:
    """
    Return (reach, horizon_s, least_speed) for ``leave_out_far_agents``.

    An agent farther than reach + its speed (at least the speed limit) times the horizon
    cannot come within any collision radius of the robot's plan within the horizon.
    """
    horizon_s = params.horizon * params.dt
    radius = max(params.ego.collision_radius, params.safety.radius)
    least_speed = max(abs(params.limits.v_max), abs(params.limits.v_min))
    return radius + least_speed * horizon_s + INTERACTION_MARGIN, horizon_s, least_speed


def speed_within_limits(speed: float, limits: Limits) -> float:
    """Return the speed clipped to [v_min, v_max]."""
    return min(max(speed, limits.v_min), limits.v_max)


def _kept_labels(obs: Observation, far: FarAgents) -> list[str]:
    """
    Return the labels of the humans, peripheral agents and obstacles kept, in that order.

    Numbered as in obs, as FarAgents.left_out is, so that a caller can name every agent a
    message mentions from its own list of obs's agents.
    """
    gone = set(far.left_out)
    counts = (('human', len(obs.human_states)), ('peripheral', len(obs.peripheral_states)),
              ('obstacle', len(obs.obstacles)))
    return [label for kind, n in counts for label in (f'{kind}_{i}' for i in range(n))
            if label not in gone]


def _joined(message: str, more: str) -> str:
    """Append ``more`` to a diagnostics message, '; '-separated."""
    return (message + '; ' if message else '') + more


class Planner:
    """Legible and proactive IBR planner (or OC / vIBR by preset) for one agent."""

    def __init__(self, params: PlannerParams | None = None, name: str = 'robot') -> None:
        self.params = params if params is not None else method_preset('ours')
        self.name = name
        self.ibr = IBRSolver(self.params, name)
        enabled = self.params.safety.enabled
        self.safety = SafetyLayer(self.params, name) if enabled else None
        if self.safety is not None and self.params.max_planning_ms > 0:
            # Under a deadline the re-solve runs to the early tolerance: its plan is made
            # exactly feasible in its dynamics and limits and its clearance measured exactly
            # afterwards, and at the settings' tolerance it took most of a crowd step's time
            # (docs/deviations.md #94); its rows are screened as IBR's are.
            self.safety.optimizer.tolerance = self.params.solver.early_tolerance
            self.safety.optimizer.screen_distance = screen_distance(self.params)
        self.guard = CommandGuard(self.params) if enabled else None
        self.deadline = Deadline(self.params.max_planning_ms)
        self._previous: PlanResult | None = None
        self._shift = 0

    def reset(self) -> None:
        """Forget warm starts and the previous plan."""
        self.ibr.reset()
        self.deadline.reset()
        if self.safety is not None:
            self.safety.reset()
        if self.guard is not None:
            self.guard.reset()
        self._previous = None
        self._shift = 0

    def plan(self, obs: Observation) -> PlanResult:
        """Plan one MPC step. Raises InvalidObservation on non-finite input."""
        start = time.perf_counter()
        check_finite(obs)
        p = self.params
        far = leave_out_far_agents(obs, *interaction_reach(p))
        world = far.observation
        validate_observation(world)
        # Robot-centred, wrapped headings: the same problem, well scaled (conditioning.py).
        frame = PlanningFrame(world)
        local = frame.local()
        static = StaticObstacles(local.obstacle_points, local.obstacle_polygons)
        problem = self._problem(local, static)
        notes = []
        blocked = goal_blocked(static, problem.goal, p.ego.collision_radius / 2)
        if blocked:
            notes.append(blocked)
        speed = float(problem.x0[3])
        if not p.limits.v_min - SPEED_TOLERANCE <= speed <= p.limits.v_max + SPEED_TOLERANCE:
            # The QP's speed bounds follow such a speed back within the limits at the
            # acceleration limit; the command is within them at once (below).
            notes.append(f'measured speed {speed:.3g} m/s is outside the limits '
                         f'[{p.limits.v_min:g}, {p.limits.v_max:g}]: the command is within '
                         f'them')
        self.deadline.start(start)
        result = self.ibr.solve(problem, self.deadline)
        ibr_done = time.perf_counter()
        diag = self._diagnostics(result)
        diag.left_out = far.left_out
        diag.goal_blocked = blocked
        ego = result.ego
        human_plans = [o.states for o in result.others]
        if self.safety is not None and ego.ok:
            ego, report = self.safety.apply(problem, ego, human_plans, result.log,
                                            stop_at=self.deadline.safety_end)
            diag.safety = report.action
            if report.action != 'clear':
                notes.append(report.message())
            diag.osqp_ms = sum(s.solve_ms for s in diag.qp_stats)
        safety_done = time.perf_counter()
        if ego.ok and np.all(np.isfinite(ego.controls)):
            out = self._planned(ego, diag, human_plans)
        else:
            out = self._fallback(problem.x0, diag, human_plans)
        if self.guard is not None:
            self._guard(problem, out, notes, _kept_labels(obs, far))
        out.speed_command = speed_within_limits(speed + float(out.control[1]) * p.dt,
                                                p.limits)
        for note in notes:
            diag.message = _joined(diag.message, note)
        if far.left_out:
            diag.message = _joined(diag.message, f'left out, too far to interact: '
                                                 f'{", ".join(far.left_out)}')
        frame.restore(out)
        out.human_states = self._all_humans(obs, far, out.human_states)
        end = time.perf_counter()
        diag.planning_ms = 1e3 * (end - start)
        self.deadline.record_after_ibr(end - ibr_done, end - safety_done)
        if 0 < p.max_planning_ms < diag.planning_ms:
            diag.message = _joined(diag.message, f'over the {p.max_planning_ms:g} ms deadline: '
                                                 f'{diag.planning_ms:.1f} ms')
        return out

    def _guard(self, problem: IBRProblem, out: PlanResult, notes: list[str],
               labels: list[str]) -> None:
        """
        Let the command guard check the plan; take its braking plan when it brakes.

        labels: the kept humans', peripheral agents' and obstacles' labels, in that order.
        """
        p = self.params
        n_h, n_p = len(problem.other_states), len(problem.peripheral)
        now = people_now(problem, p.dt)
        people_xy, people_velocity = now
        # static surfaces within the braking path's reach, edges sampled finely enough that
        # no part of one is missed by more than a centimetre
        reach = abs(float(problem.x0[3])) * p.horizon * p.dt + p.safety.radius
        surface = problem.static.surface_samples(problem.x0[:2], reach, GUARD_SPACING)
        n_o, n_s = len(problem.obstacles), len(surface)
        # people who may stop where they are, standing there (after everyone else)
        # and those who may turn back, walking back at their speed (after those)
        may_stop = people_who_may_stop(problem, p, now)
        may_turn = people_who_may_turn_back(problem, p, now)
        bodies = Bodies.of(
            labels + ['a static obstacle'] * n_s
            + [f'{labels[i]} (if they stop)' for i in may_stop]
            + [f'{labels[i]} (if they turn back)' for i in may_turn],
            np.concatenate([people_xy, problem.obstacles[:, :2], surface[:, :2],
                            people_xy[may_stop], people_xy[may_turn]]),
            np.concatenate([np.zeros(n_h + n_p),
                            problem.obstacles[:, 2] - p.ego.collision_radius / 2,
                            surface[:, 2] + p.safety.obstacle_stop_distance
                            - p.safety.stop_radius, np.zeros(len(may_stop) + len(may_turn))]),
            np.concatenate([people_velocity, np.zeros((n_o + n_s + len(may_stop), 2)),
                            -people_velocity[may_turn]]))
        plan = Trajectory(out.robot_states, out.robot_controls)
        chosen, report = self.guard.check(problem.x0, plan, bodies)
        out.diagnostics.guard = report.action
        if report.action != 'clear':
            out.robot_states, out.robot_controls = chosen.states, chosen.controls
            out.control = chosen.controls[0].copy()
            notes.append(report.message())

    def _all_humans(self, obs: Observation, far: FarAgents,
                    planned: list[np.ndarray]) -> list[np.ndarray]:
        """Return one (N+1, 4) path per human of obs: IBR's, or constant velocity if left out."""
        if len(far.kept_humans) == len(obs.human_states):
            return planned
        p = self.params
        paths = list(constant_velocity_states(obs.human_states, p.horizon, p.dt))
        for i, path in zip(far.kept_humans, planned):
            paths[i] = path
        return paths

    def _problem(self, obs: Observation, static: StaticObstacles) -> IBRProblem:
        """Return IBR's input from an observation in the planning frame."""
        p = self.params
        x0 = obs.robot_state.copy()
        goal = goal_heading_near(obs.robot_goal, x0)
        humans = obs.human_states
        if obs.human_goals is not None:
            human_goals = np.array([goal_heading_near(g, h)
                                    for g, h in zip(obs.human_goals, humans)]).reshape(-1, 3)
        else:
            human_goals = np.array([inferred_goal(h) for h in humans]).reshape(-1, 3)
        peripheral = constant_velocity_positions(obs.peripheral_states, p.horizon, p.dt)
        ego_walls = self._static_rows(obs, static, p.ego.collision_radius / 2)
        other_walls = self._static_rows(obs, static, p.other.collision_radius / 2)
        return IBRProblem(x0, goal, humans, human_goals, peripheral, ego_walls, other_walls,
                          obs.obstacles.copy(), static)

    def _static_rows(self, obs: Observation, static: StaticObstacles, clearance: float
                     ) -> np.ndarray | StaticRows:
        """Return an agent's wall rows, with its obstacle rows when there are obstacles."""
        walls = wall_rows(obs.walls, clearance)
        if not len(static) or self.params.obstacle_rows == 0:
            return walls
        return StaticRows(walls, static, clearance, self.params.obstacle_rows,
                          self.params.obstacle_reach)

    def _diagnostics(self, result: IBRResult) -> PlanDiagnostics:
        """Return what IBR did: its solves, rounds, inconvenience, and what the deadline left."""
        p = self.params
        diag = PlanDiagnostics(
            qp_stats=result.log.stats, ibr_rounds=result.rounds,
            inconvenience={self.name: float(result.inconvenience[0]),
                           **{f'human_{i}': float(v)
                              for i, v in enumerate(result.inconvenience[1:])}},
            max_slack=float(result.ego.max_slack))
        diag.osqp_ms = sum(s.solve_ms for s in diag.qp_stats)
        if result.deadline_hit:
            diag.message = f'deadline: returned IBR round {result.rounds} of {p.ibr_rounds}'
            if result.skipped_ideals or result.skipped_responses:
                diag.message += (f' ({result.skipped_ideals} human ideal(s) left as '
                                 f'straight-line guesses, {result.skipped_responses} human '
                                 f'response(s) skipped)')
            if result.stopped_solves:
                diag.message += (f'; {result.stopped_solves} solve(s) stopped at the '
                                 f'deadline')
        return diag

    def _planned(self, ego: Trajectory, diag: PlanDiagnostics,
                 human_states: list[np.ndarray]) -> PlanResult:
        """Return the robot's plan (its first control clipped) and keep it for a fallback."""
        p = self.params
        lim = p.limits
        control = dynamics.clip_control(ego.controls[0], lim.omega_max, lim.accel_max)
        # OSQP meets the control box only to its tolerance (~1e-6): clip the whole plan.
        box = np.array([lim.omega_max, lim.accel_max])
        out = PlanResult(control=control, robot_states=ego.states,
                         robot_controls=np.clip(ego.controls, -box, box),
                         human_states=human_states, diagnostics=diag, dt=p.dt)
        self._previous, self._shift = out, 0
        return out

    def _fallback(self, x0: np.ndarray, diag: PlanDiagnostics,
                  human_states: list[np.ndarray]) -> PlanResult:
        """Return the previous plan shifted by one more step, else braking."""
        p = self.params
        prev = self._previous
        self._shift += 1
        if prev is not None and self._shift < p.horizon:
            controls = np.vstack([prev.robot_controls[self._shift:],
                                  np.zeros((self._shift, 2))])
            diag.mode = 'fallback_shifted'
        else:
            controls = braking_controls(x0, p)     # to rest, then stay (never reversing)
            diag.mode = 'fallback_brake'
        lim = p.limits
        controls[0] = dynamics.clip_control(controls[0], lim.omega_max, lim.accel_max)
        failed = [s.status for s in diag.qp_stats
                  if s.status not in SOLVED_STATUSES]
        reasons = ', '.join(sorted(set(failed))) or 'non-finite plan'
        diag.message = _joined(diag.message, f'QP failed ({reasons}): {diag.mode}')
        states = dynamics.rollout(x0, controls, p.dt)
        return PlanResult(control=controls[0].copy(), robot_states=states,
                          robot_controls=controls, human_states=human_states,
                          diagnostics=diag, dt=p.dt)
