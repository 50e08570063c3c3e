"""
Robustness beyond the paper: a well-scaled planning frame and a safety layer.

Three pieces, each used by the planner facade (``planner.py``) or IBR (``ibr.py``):

- ``PlanningFrame``: the planner works in a frame centred on the robot with every heading
  wrapped to [-pi, pi), and maps its plans back. The problem is exactly invariant under
  translation and whole turns, but OSQP's tolerances are absolute: in map coordinates far
  from the origin (UTM: ~5e6 m) or with odometry headings of many turns the solves silently
  lose accuracy, or fail. ``magnitude_problem`` names what no frame can fix.
- ``nearer_far_agents``: an agent hundreds of metres away gives a collision row with
  coefficients ~1e3 and a bound ~1e6 that OSQP cannot meet to its tolerance; the row is
  inactive anyway, so the agent is moved along the same line to ``FAR_AGENT`` metres.
- ``SafetyLayer`` (``PlannerParams.safety``, off by default): a human who does not cooperate
  (the ``unaware`` model never avoids) can leave the robot too little room when the robot
  plans with the paper's inconvenience budget against a model of a cooperative human. After
  IBR, the robot's plan is checked against a constant-velocity prediction of every
  interacting human; when it comes closer than ``safety.trigger_radius`` within
  ``safety.check_time``, the robot's follower problem is solved again against both the
  modelled plans and the predictions (collision radius ``safety.radius``), without the
  budget and with a stiffer slack weight.
  If even that plan stays closer than ``safety.brake_radius``, braking along the re-solved
  path is taken instead when it keeps more clearance. See docs/reliability.md.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import math

from legible_nav.core import dynamics
from legible_nav.core.types import Observation, PlanResult, Wall
from legible_nav.core.params import PlannerParams
from legible_nav.core.scp import AgentOptimizer, SolveLog, Trajectory
import numpy as np


# Largest distances (m) from the robot of its goal and of the other agents and their goals
# the planner accepts: far beyond any 2.5 s interaction, and small enough that every QP (the
# modelled humans' too, which are solved in the robot-centred frame) stays well scaled.
MAX_GOAL_RANGE = 1000.0
MAX_AGENT_RANGE = 200.0
# Largest measured speed (m/s) the planner accepts (the limits allow 1.5 m/s).
MAX_SPEED = 50.0
# Collision rows against agents farther than this (m) from the linearisation point are
# written for a virtual agent this far away on the same line: inactive in both cases, since
# no plan moves that far from its linearisation point within one SCP iteration.
FAR_AGENT = 50.0


def magnitude_problem(obs: Observation) -> str | None:
    """
    Say what is beyond the MAX_* ranges or MAX_SPEED in a finite observation.

    None when everything is within.
    """
    origin = obs.robot_state[:2]
    points = [('robot_goal', obs.robot_goal[None, :2], MAX_GOAL_RANGE),
              ('human_states', obs.human_states[:, :2], MAX_AGENT_RANGE),
              ('peripheral_states', obs.peripheral_states[:, :2], MAX_AGENT_RANGE)]
    if obs.human_goals is not None:
        points.append(('human_goals', obs.human_goals[:, :2], MAX_AGENT_RANGE))
    for name, xy, limit in points:
        if len(xy):
            far = float(np.max(np.hypot(*(xy - origin).T)))
            if far > limit:
                return (f'{name} is {far:.6g} m from the robot; the planner takes '
                        f'{"goals" if name == "robot_goal" else "agents"} within {limit:g} m '
                        f'of the robot')
    for name, states in (('robot_state', obs.robot_state[None]),
                         ('human_states', obs.human_states),
                         ('peripheral_states', obs.peripheral_states)):
        if len(states):
            fastest = float(np.max(np.abs(states[:, 3])))
            if fastest > MAX_SPEED:
                return (f'{name} has speed {fastest:.6g} m/s; the planner takes measured '
                        f'speeds within +-{MAX_SPEED:g} m/s')
    return None


def _whole_turns(theta: np.ndarray | float) -> np.ndarray:
    """Return the whole turns (multiples of 2 pi) in a heading: theta - wrap(theta)."""
    theta = np.asarray(theta, float)
    return theta - dynamics.wrap_angle(theta)


class PlanningFrame:
    """
    Robot-centred coordinates with wrapped headings, and the way back.

    ``local`` gives the observation the planner solves; ``restore`` maps a PlanResult made
    from it back to the caller's frame (positions shifted back, each agent's whole turns
    added back, the measured robot state as row 0 exactly). Controls need no change.
    """

    def __init__(self, obs: Observation) -> None:
        self.world = obs
        self.origin = obs.robot_state[:2].copy()
        self.robot_turns = float(_whole_turns(obs.robot_state[2]))
        self.human_turns = _whole_turns(obs.human_states[:, 2])

    def local(self) -> Observation:
        """Return the observation in the planning frame."""
        obs, o = self.world, self.origin
        robot = obs.robot_state.copy()
        robot[:2] -= o
        robot[2] -= self.robot_turns
        goal = obs.robot_goal.copy()
        goal[:2] -= o
        humans = obs.human_states.copy()
        humans[:, :2] -= o
        humans[:, 2] -= self.human_turns
        goals = None
        if obs.human_goals is not None:
            goals = obs.human_goals.copy()
            goals[:, :2] -= o
        peripheral = obs.peripheral_states.copy()
        peripheral[:, :2] -= o
        peripheral[:, 2] = dynamics.wrap_angle(peripheral[:, 2])
        walls = tuple(_shifted_wall(w, o) for w in obs.walls)
        return Observation(robot_state=robot, robot_goal=goal, human_states=humans,
                           human_goals=goals, peripheral_states=peripheral, walls=walls)

    def restore(self, result: PlanResult) -> PlanResult:
        """Map result (from ``local()``) back to the caller's frame, in place; return it."""
        states = result.robot_states
        states[:, :2] += self.origin
        states[:, 2] += self.robot_turns
        states[0] = self.world.robot_state
        for i, human in enumerate(result.human_states):
            human[:, :2] += self.origin
            if i < len(self.human_turns):
                human[:, 2] += self.human_turns[i]
        return result


def _shifted_wall(wall: Wall, origin: np.ndarray) -> Wall:
    """Return the same wall in coordinates with ``origin`` at zero."""
    ox, oy = float(origin[0]), float(origin[1])
    return Wall(p1=(wall.p1[0] - ox, wall.p1[1] - oy), p2=(wall.p2[0] - ox, wall.p2[1] - oy),
                free_side=(wall.free_side[0] - ox, wall.free_side[1] - oy))


def nearer_far_agents(others: np.ndarray, own: np.ndarray,
                      distance: float = FAR_AGENT) -> np.ndarray:
    """
    Move others farther than ``distance`` from ``own`` along the same line to it.

    others (M, N+1, 2), own (N+1, 2) positions; a copy only when something moved.
    """
    if not len(others):
        return others
    diff = others - own[None]
    dist = np.hypot(diff[..., 0], diff[..., 1])
    far = dist > distance
    if not far.any():
        return others
    scale = np.where(far, distance / np.where(far, dist, 1.0), 1.0)
    return own[None] + diff * scale[..., None]


def constant_velocity_positions(states: np.ndarray, horizon: int, dt: float) -> np.ndarray:
    """(H, N+1, 2) positions p + v [cos, sin] t dt of agents (H, 4) that keep their velocity."""
    states = np.asarray(states, float).reshape(-1, 4)
    if not len(states):
        return np.zeros((0, horizon + 1, 2))
    t = np.arange(horizon + 1) * dt
    vel = states[:, 3:4] * np.stack([np.cos(states[:, 2]), np.sin(states[:, 2])], -1)
    return states[:, None, :2] + vel[:, None, :] * t[None, :, None]


def clearance(positions: np.ndarray, predictions: np.ndarray, steps: int) -> float:
    """
    Return the smallest distance between a plan and predictions over states 1..steps.

    positions (N+1, 2), predictions (H, N+1, 2); inf without predictions.
    """
    if not len(predictions):
        return math.inf
    d = positions[None, 1:steps + 1] - predictions[:, 1:steps + 1]
    return float(np.min(np.hypot(d[..., 0], d[..., 1])))


def braking_controls(x0: np.ndarray, params: PlannerParams,
                     omegas: np.ndarray | None = None) -> np.ndarray:
    """
    Return (N, 2) controls that stop as fast as the limits allow, then stay at rest.

    The speed never reverses. Turn rates are ``omegas`` (N,) clipped to the limits, or 0.
    """
    lim, dt, n_steps = params.limits, params.dt, params.horizon
    controls = np.zeros((n_steps, 2))
    if omegas is not None:
        controls[:, 0] = np.clip(omegas, -lim.omega_max, lim.omega_max)
    v = float(x0[3])
    for t in range(n_steps):
        controls[t, 1] = min(max(-v / dt, -lim.accel_max), lim.accel_max)
        v += controls[t, 1] * dt
    return controls


def braking_along(plan: Trajectory, x0: np.ndarray, params: PlannerParams) -> Trajectory:
    """Keep the plan's turn rates with the hardest deceleration to rest the limits allow."""
    controls = braking_controls(x0, params, plan.controls[:, 0])
    return Trajectory(dynamics.rollout(x0, controls, params.dt), controls)


@dataclass
class SafetyReport:
    """What the safety layer did in one step."""

    action: str                # 'clear' | 'replanned' | 'brake' | 'kept' (re-solve failed)
    clearance_before: float    # m, to the constant-velocity predictions, within check_time
    clearance_after: float

    def message(self) -> str:
        """One line for PlanDiagnostics.message."""
        return (f'safety {self.action}: clearance to constant-velocity humans '
                f'{self.clearance_before:.2f} -> {self.clearance_after:.2f} m')


class SafetyLayer:
    """Checks the robot's IBR plan against constant-velocity humans; re-solves if too close."""

    def __init__(self, params: PlannerParams, name: str = 'robot') -> None:
        self.params = params
        s = params.safety
        cost = replace(params.ego, budget=None, slack_weight=s.slack_weight,
                       collision_radius=s.radius, follower_iterations=s.iterations)
        self.optimizer = AgentOptimizer(f'{name}_safety', cost, params.limits,
                                        params.horizon, params.dt, params.solver,
                                        params.wall_slack_weight)
        # states 1..steps are checked (a hair below a whole step rounds down)
        steps = int(math.ceil(s.check_time / params.dt - 1e-9))
        self.steps = max(1, min(params.horizon, steps))

    def reset(self) -> None:
        """Forget warm starts."""
        self.optimizer.reset()

    def apply(self, x0: np.ndarray, goal: np.ndarray, plan: Trajectory,
              human_states: np.ndarray, human_plans: list[np.ndarray],
              peripheral: np.ndarray, walls: np.ndarray,
              log: SolveLog | None = None) -> tuple[Trajectory, SafetyReport]:
        """
        Return the plan to execute and what was done.

        x0 (4,), goal (3,): the robot's state and goal; plan: its IBR plan; human_states
        (H, 4): measured humans; human_plans: IBR's plans of them, (N+1, 4) each; peripheral
        (P, N+1, 2) predicted positions; walls (W, 3) half-plane rows for the robot.
        """
        p, s = self.params, self.params.safety
        predictions = constant_velocity_positions(human_states, p.horizon, p.dt)
        before = clearance(plan.states[:, :2], predictions, self.steps)
        if before >= s.trigger_radius:
            return plan, SafetyReport('clear', before, before)
        fixed = [h[:, :2] for h in human_plans] + list(predictions) + list(peripheral)
        fixed = nearer_far_agents(np.stack(fixed, 0), plan.states[:, :2])
        safe = self.optimizer.solve_follower(x0, goal, walls, fixed, plan, None, log)
        chosen, action = plan, 'kept'
        if safe.ok and np.all(np.isfinite(safe.controls)) and np.all(np.isfinite(safe.states)):
            chosen, action = safe, 'replanned'
        after = clearance(chosen.states[:, :2], predictions, self.steps)
        if after < s.brake_radius:
            braking = braking_along(chosen, x0, p)
            braked = clearance(braking.states[:, :2], predictions, self.steps)
            if braked > after:
                chosen, action, after = braking, 'brake', braked
        return chosen, SafetyReport(action, before, after)
