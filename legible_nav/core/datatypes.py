"""
The data every robot policy takes and returns (planner, baselines, simulated humans).

States are ``[px, py, theta, v]`` (world frame, metres, radians, m/s); controls are
``[omega, a]`` (rad/s, m/s^2). Arrays are float64 numpy arrays. ``SOLVED_STATUSES`` is the
one list of OSQP statuses whose answer counts.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


# The OSQP statuses whose answer the planner uses; any other status is a failed solve.
SOLVED_STATUSES = ('solved', 'solved inaccurate')


@dataclass(frozen=True)
class Wall:
    """A straight wall: the infinite line through p1 and p2; agents keep to free_side."""

    p1: tuple[float, float]
    p2: tuple[float, float]
    free_side: tuple[float, float]

    def halfplane(self) -> tuple[np.ndarray, float]:
        """Return (n, b) with unit normal n such that free points satisfy n . p >= b."""
        p1 = np.asarray(self.p1, float)
        p2 = np.asarray(self.p2, float)
        d = p2 - p1
        length = float(np.hypot(*d))
        if length < 1e-9:
            raise ValueError(f'wall p1 and p2 coincide: {self.p1}')
        n = np.array([-d[1], d[0]]) / length
        side = float(n @ (np.asarray(self.free_side, float) - p1))
        if abs(side) < 1e-9:
            raise ValueError(f'wall free_side {self.free_side} lies on the wall line')
        if side < 0:
            n = -n
        return n, float(n @ p1)


@dataclass
class Observation:
    """What a robot policy sees at one planning step."""

    robot_state: np.ndarray                  # (4,)
    robot_goal: np.ndarray                   # (2,) [x, y] or (3,) [x, y, heading]
    human_states: np.ndarray                 # (H, 4) interacting humans
    human_goals: np.ndarray | None = None    # (H, 2) or (H, 3); None: inferred (planner)
    peripheral_states: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    walls: tuple[Wall, ...] = ()
    # (K, 3) static discs [x, y, radius]: something known to be there that is not tracked (a
    # person whose track went bad); every agent keeps its own radius from each disc's edge
    obstacles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    # static geometry (a building, furniture, what a laser sees), kept out of every agent's
    # plan by half-plane rows (obstacles.py): points (P, 3) [x, y, radius] (radius 0 a laser
    # return, half a cell a costmap cell) and polygons (V, 2) (two vertices: a thin wall)
    obstacle_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    obstacle_polygons: tuple[np.ndarray, ...] = ()

    def __post_init__(self) -> None:
        self.robot_state = np.asarray(self.robot_state, float).reshape(4)
        self.robot_goal = np.asarray(self.robot_goal, float).reshape(-1)
        if self.robot_goal.size not in (2, 3):
            raise ValueError(f'robot_goal takes [x, y] or [x, y, heading], got '
                             f'{self.robot_goal.tolist()}')
        self.human_states = np.asarray(self.human_states, float).reshape(-1, 4)
        if self.human_goals is not None:
            goals = np.asarray(self.human_goals, float)
            self.human_goals = goals.reshape(len(self.human_states), -1) if goals.size else \
                goals.reshape(0, 2)
        self.peripheral_states = np.asarray(self.peripheral_states, float).reshape(-1, 4)
        self.walls = tuple(self.walls)
        self.obstacles = np.asarray(self.obstacles, float).reshape(-1, 3)
        points = np.asarray(self.obstacle_points, float)
        if points.ndim == 2 and points.shape[1] == 2:
            points = np.column_stack([points, np.zeros(len(points))])
        self.obstacle_points = points.reshape(-1, 3)
        self.obstacle_polygons = tuple(np.asarray(p, float).reshape(-1, 2)
                                       for p in self.obstacle_polygons)


@dataclass
class QPStat:
    """One OSQP solve: which problem, its status, iterations and OSQP's own solve time."""

    agent: str         # the agent; agents solved side by side: their names, comma-separated
    kind: str          # 'ideal' or 'follower'
    status: str
    iterations: int
    solve_ms: float


@dataclass
class PlanDiagnostics:
    """What a planning step did, for logs, /diagnostics and benchmarks."""

    planning_ms: float = 0.0
    osqp_ms: float = 0.0
    qp_stats: list[QPStat] = field(default_factory=list)
    ibr_rounds: int = 0
    inconvenience: dict[str, float] = field(default_factory=dict)
    max_slack: float = 0.0
    mode: str = 'planning'   # planning | fallback_shifted | fallback_brake | stopped
    safety: str = ''         # safety layer (safety.py): '' off | clear | replanned | kept | late
    # command guard (safety.py): '' off | clear | kept | evade | brake | stopped
    guard: str = ''
    left_out: list[str] = field(default_factory=list)   # agents too far to interact
    goal_blocked: str = ''   # why the robot cannot reach its goal ('' when it can)
    message: str = ''

    @property
    def deadline_cut(self) -> bool:
        """Tell whether the step's deadline cut its IBR short (``Planner._diagnostics``)."""
        return self.message.startswith('deadline')

    @property
    def qp_failures(self) -> int:
        """Count the solves OSQP did not finish as solved."""
        return sum(1 for s in self.qp_stats if s.status not in SOLVED_STATUSES)


@dataclass
class PlanResult:
    """A policy's answer: first control, the robot's plan, its model of the humans."""

    control: np.ndarray                      # (2,) [omega, a] to apply now
    robot_states: np.ndarray                 # (N+1, 4) planned states, row 0 = measured
    robot_controls: np.ndarray               # (N, 2)
    human_states: list[np.ndarray] = field(default_factory=list)   # predicted (N+1, 4) each
    diagnostics: PlanDiagnostics = field(default_factory=PlanDiagnostics)
    dt: float = 0.1
    # the speed to command (m/s), when it is not row 0's speed plus one step of the
    # acceleration: the planner plans from a measured speed brought within the limits
    speed_command: float | None = None

    @property
    def omega(self) -> float:
        """Yaw rate command (rad/s)."""
        return float(self.control[0])

    @property
    def accel(self) -> float:
        """Acceleration command (m/s^2)."""
        return float(self.control[1])

    def unicycle_command(self) -> tuple[float, float]:
        """(v, omega) for a base: the speed reached after one step, and the yaw rate."""
        if self.speed_command is not None:
            return float(self.speed_command), float(self.control[0])
        v_next = float(self.robot_states[0, 3] + self.control[1] * self.dt)
        return v_next, float(self.control[0])


class RobotPolicy(Protocol):
    """Anything that drives the robot: the IBR planner, OC, vIBR, SFM, HJ."""

    def reset(self) -> None:
        """Forget all state from a previous episode."""

    def plan(self, obs: Observation) -> PlanResult:
        """Return the control to apply now and the plan behind it."""
