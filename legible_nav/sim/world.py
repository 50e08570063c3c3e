"""
Closed-loop episodes: every agent plans from the same measured states each step.

``World`` holds the true states and integrates them with the exact DEU step; the in-process
``run_episode`` and the ROS ``simulator`` node both drive it, so a lockstep ROS run repeats an
in-process episode. Each step: the robot's control comes from its policy (or from cmd_vel),
each simulated human plans from the same states, its control is multiplied by
(1 + noise xi), xi ~ N(0, I), and clipped to the limits (the reference does not clip: a
documented deviation), then every agent takes one exact step.

Static obstacles (the scenario's polygons and circles) are in every agent's observation, so
planning humans avoid them as the robot does. With a route, the robot's goal each step is
the route point ``ROUTE_LOOKAHEAD`` ahead of it (``core.route.RouteFollower``, one per
episode), the scenario's robot goal near the end. With a goal tolerance, an agent within it
of its goal has arrived: it brakes to rest and stays there (it plans no more), and the
episode ends when every agent has arrived.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import time

from legible_nav.core import dynamics
from legible_nav.core.datatypes import Observation, PlanResult, RobotPolicy
from legible_nav.core.params import Limits, PlannerParams
from legible_nav.core.route import ROUTE_LOOKAHEAD, RouteFollower
from legible_nav.core.safety import braking_control
from legible_nav.core.scp import goal_heading_near
from legible_nav.sim.humans import HumanPolicy, make_human
from legible_nav.sim.scenarios import Scenario
import numpy as np


TELEOP = 'teleop'
DEFAULT_NOISE = 0.05


@dataclass
class EpisodeResult:
    """Everything an episode produced, enough to compute every metric and figure."""

    scenario: Scenario
    method: str
    human_models: list[str]
    seed: int
    dt: float
    robot_states: np.ndarray            # (T+1, 4)
    robot_controls: np.ndarray          # (T, 2)
    human_states: np.ndarray            # (H, T+1, 4)
    human_controls: np.ndarray          # (H, T, 2)
    robot_goal: np.ndarray              # (3,)
    human_goals: np.ndarray             # (H, 3)
    planning_ms: list[float] = field(default_factory=list)
    modes: list[str] = field(default_factory=list)
    robot_plans: list[np.ndarray] = field(default_factory=list)
    human_predictions: list[list[np.ndarray]] = field(default_factory=list)


class World:
    """True states of the robot, the humans and the peripheral agents."""

    def __init__(self, scenario: Scenario, human_models: list[str] | str, seed: int = 0,
                 noise: float = DEFAULT_NOISE, limits: Limits | None = None,
                 dt: float = 0.1) -> None:
        n_h = len(scenario.humans)
        # one name: the model of every human the scenario gives none (scenarios.py)
        models = scenario.human_models(human_models) if isinstance(human_models, str) \
            else list(human_models)
        if len(models) != n_h:
            raise ValueError(f'{len(models)} human models for {n_h} humans')
        self.scenario = scenario
        self.models = models
        self.seed = int(seed)
        self.noise = float(noise)
        self.limits = limits or Limits()
        self.dt = dt
        self.rng = np.random.default_rng(self.seed)
        self.humans: list[HumanPolicy | None] = [
            None if m == TELEOP else
            make_human(m, f'human_{i}', tuple(self.observation_row(i, j) for j in mates))
            for i, (m, mates) in enumerate(zip(models, scenario.group_mates()))]
        self.robot_goal = np.array(scenario.robot.goal, float)
        self.human_goals = np.array([h.goal for h in scenario.humans], float).reshape(-1, 3)
        self.robot = np.array(scenario.robot.start, float)
        self.human = np.array([h.start for h in scenario.humans], float).reshape(-1, 4)
        self.peripheral = np.array([p.start for p in scenario.peripheral],
                                   float).reshape(-1, 4)
        self.steps = 0
        self.max_steps = int(round(scenario.duration / dt))
        self.robot_log = [self.robot.copy()]
        self.human_log = [self.human.copy()]
        self.robot_controls: list[np.ndarray] = []
        self.human_controls_log: list[np.ndarray] = []
        self.obstacle_points = scenario.obstacle_points()
        self.obstacle_polygons = scenario.obstacle_polygons()
        # the route's progress lives here, once per episode, next to the states it follows;
        # it ends at the robot goal even where that was changed (the simulator's robot_goal)
        self.route = (RouteFollower(np.vstack([scenario.route, self.robot_goal[:2]]),
                                    final_heading=self.robot_goal[2])
                      if scenario.route else None)
        self.route_lookahead = ROUTE_LOOKAHEAD
        # arrived[0]: the robot, arrived[1 + i]: human i; once arrived, always arrived
        self.arrived = np.zeros(1 + n_h, bool)
        self._braking = PlannerParams(dt=dt, limits=self.limits)
        self._update()

    def _update(self) -> None:
        """Set this step's robot goal and the arrivals from the current states."""
        self.robot_step_goal = (self.route.goal(self.robot[:2], self.route_lookahead)
                                if self.route is not None else self.robot_goal.copy())
        tol = self.scenario.goal_tolerance
        if tol > 0:
            pts = np.vstack([self.robot[None, :2], self.human[:, :2]])
            goals = np.vstack([self.robot_goal[None, :2], self.human_goals[:, :2]])
            self.arrived |= np.hypot(*(pts - goals).T) <= tol

    @property
    def robot_arrived(self) -> bool:
        """Tell whether the robot has come within the goal tolerance of its goal."""
        return bool(self.arrived[0])

    @property
    def time(self) -> float:
        """Return the simulated time in seconds."""
        return self.steps * self.dt

    def robot_observation(self) -> Observation:
        """
        Return what the robot measures: every true state, the humans' goals, the walls.

        Its goal is this step's (on the route, if there is one); the static obstacles are
        the scenario's.
        """
        return Observation(robot_state=self.robot.copy(),
                           robot_goal=self.robot_step_goal.copy(),
                           human_states=self.human.copy(), human_goals=self.human_goals.copy(),
                           peripheral_states=self.peripheral.copy(),
                           walls=self.scenario.walls, obstacle_points=self.obstacle_points,
                           obstacle_polygons=self.obstacle_polygons)

    def human_observation(self, i: int) -> Observation:
        """
        Human i's view: itself as ego, the robot and the other humans as the others.

        The robot's goal in it is the robot's goal of this step (on its route, if any), with
        the heading the robot's planner gives a goal without one.
        """
        # the rows: observation_row
        others = [self.robot] + [self.human[j] for j in range(len(self.human)) if j != i]
        robot_goal = (self.robot_step_goal if len(self.robot_step_goal) == 3
                      else goal_heading_near(self.robot_step_goal, self.robot))
        goals = [robot_goal] + [self.human_goals[j] for j in range(len(self.human)) if j != i]
        return Observation(robot_state=self.human[i].copy(),
                           robot_goal=self.human_goals[i].copy(),
                           human_states=np.array(others), human_goals=np.array(goals),
                           peripheral_states=self.peripheral.copy(), walls=self.scenario.walls,
                           obstacle_points=self.obstacle_points,
                           obstacle_polygons=self.obstacle_polygons)

    @staticmethod
    def observation_row(i: int, j: int) -> int:
        """Return the row of human j among the others in human i's observation."""
        return 1 + j - (j > i)

    def human_controls(self, external: dict[int, np.ndarray] | None = None) -> np.ndarray:
        """
        Return every human's control for this step.

        Simulated humans plan (with noise), or brake to rest once arrived; teleoperated ones
        take ``external[i]`` (zero when absent).
        """
        lim = self.limits
        out = np.zeros((len(self.human), 2))
        for i, policy in enumerate(self.humans):
            if policy is None:
                u = np.asarray((external or {}).get(i, np.zeros(2)), float)
            elif self.arrived[1 + i]:
                u = braking_control(self.human[i], self._braking)
            else:
                u = np.asarray(policy.control(self.human_observation(i)), float)
                if self.noise > 0:
                    u = u * (1.0 + self.noise * self.rng.standard_normal(2))
            out[i] = dynamics.clip_control(u, lim.omega_max, lim.accel_max)
        return out

    def velocity_command_control(self, v_cmd: float, omega_cmd: float, v: float) -> np.ndarray:
        """
        Return [omega, a] with which a base tracks (v_cmd, omega_cmd) for a step from v.

        a = (v_cmd - v) / dt and omega = omega_cmd, clipped to the limits. The ROS simulator
        applies cmd_vel this way and run_episode applies a policy's unicycle_command() this
        way, so a lockstep ROS run and an in-process run are the same computation to the last
        bit (the closed loop amplifies 1e-16 differences into visibly different episodes).
        """
        lim = self.limits
        u = np.array([float(omega_cmd), (float(v_cmd) - float(v)) / self.dt])
        return dynamics.clip_control(u, lim.omega_max, lim.accel_max)

    def robot_control(self, v_cmd: float, omega_cmd: float) -> np.ndarray:
        """
        Return the robot's [omega, a] for the command (v_cmd, omega_cmd) this step.

        Tracks the command (``velocity_command_control``) until the robot has arrived, then
        brakes straight to rest and stays there.
        """
        if self.robot_arrived:
            return braking_control(self.robot, self._braking)
        return self.velocity_command_control(v_cmd, omega_cmd, self.robot[3])

    def advance(self, robot_control: np.ndarray, human_controls: np.ndarray) -> None:
        """One exact step of every agent; controls are clipped to the limits."""
        lim = self.limits
        ur = dynamics.clip_control(robot_control, lim.omega_max, lim.accel_max)
        self.robot = np.array(dynamics.step_scalar(self.robot, ur, self.dt))
        hc = np.asarray(human_controls, float).reshape(-1, 2)
        self.human = np.array([dynamics.step_scalar(h, u, self.dt)
                               for h, u in zip(self.human, hc)]).reshape(-1, 4)
        self.peripheral = np.array([dynamics.step_scalar(p, (0.0, 0.0), self.dt)
                                    for p in self.peripheral]).reshape(-1, 4)
        self.steps += 1
        self.robot_log.append(self.robot.copy())
        self.human_log.append(self.human.copy())
        self.robot_controls.append(ur)
        self.human_controls_log.append(hc.copy())
        self._update()

    def at_goals(self) -> bool:
        """Every agent has arrived within the scenario's goal tolerance (never, when it is 0)."""
        return self.scenario.goal_tolerance > 0 and bool(np.all(self.arrived))

    @property
    def done(self) -> bool:
        """Tell whether the episode is over: duration reached or everyone at the goal."""
        return self.steps >= self.max_steps or self.at_goals()

    def result(self, method: str, planning_ms: list[float] | None = None,
               modes: list[str] | None = None) -> EpisodeResult:
        """Return the episode so far."""
        t = self.steps
        return EpisodeResult(
            scenario=self.scenario, method=method, human_models=list(self.models),
            seed=self.seed, dt=self.dt, robot_states=np.array(self.robot_log),
            robot_controls=np.array(self.robot_controls).reshape(t, 2),
            human_states=np.stack(self.human_log, axis=1).reshape(len(self.human), t + 1, 4),
            human_controls=(np.stack(self.human_controls_log, axis=1) if t
                            else np.zeros((len(self.human), 0, 2))),
            robot_goal=self.robot_goal.copy(), human_goals=self.human_goals.copy(),
            planning_ms=list(planning_ms or []), modes=list(modes or []))


def run_episode(scenario: Scenario, robot_policy: RobotPolicy, human_models: list[str] | str,
                seed: int = 0, method: str = '', noise: float = DEFAULT_NOISE,
                record_plans: bool = False, dt: float = 0.1) -> EpisodeResult:
    """
    Simulate one episode in process and return everything it produced.

    ``planning_ms``, ``modes`` (and the recorded plans) are those of the steps the robot
    planned: every step until it arrived.
    """
    world = World(scenario, human_models, seed=seed, noise=noise, dt=dt)
    robot_policy.reset()
    times: list[float] = []
    modes: list[str] = []
    plans: list[np.ndarray] = []
    predictions: list[list[np.ndarray]] = []
    while not world.done:
        if world.robot_arrived:
            # arrived: the policy is asked no more, the robot brakes to rest and stays
            world.advance(world.robot_control(0.0, 0.0), world.human_controls())
            continue
        obs = world.robot_observation()
        start = time.perf_counter()
        plan: PlanResult = robot_policy.plan(obs)
        times.append(1e3 * (time.perf_counter() - start))
        modes.append(plan.diagnostics.mode)
        if record_plans:
            plans.append(plan.robot_states.copy())
            predictions.append([h.copy() for h in plan.human_states])
        # As a base does with cmd_vel (and as the ROS simulator does): track the command.
        v_cmd, omega_cmd = plan.unicycle_command()
        world.advance(world.robot_control(v_cmd, omega_cmd), world.human_controls())
    result = world.result(method, times, modes)
    result.robot_plans = plans
    result.human_predictions = predictions
    return result
