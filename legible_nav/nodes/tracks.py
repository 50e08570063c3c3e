"""
The planner node's latest inputs and the Observation built from them, without ROS.

The node's subscriptions check every message and convert it to numbers (``conversions``);
``LatestInputs`` keeps the latest of them -- odometry, the robot's goal and one ``Track`` per
agent id -- and turns them into the core's Observation, ageing the tracks on the way:

- a human whose pose is at most ``human_timeout`` old is modelled (it takes part in IBR),
  heading for its goal, or for the goal inferred straight ahead when none arrived;
- older, up to ``human_drop_timeout``, it is predicted at constant velocity from where it was
  last seen to where it would be now, as a peripheral agent (an id listed as peripheral is
  predicted so from the start);
- older, for ``hold_time`` more, it is held as an obstacle (``Observation.obstacles``) where
  it was last seen, its radius a person's plus ``hold_growth`` for every second since
  ``human_timeout``: where the person may have walked to since. A track goes stale this way
  whether its source went quiet or its messages turned invalid (the node refuses those, so
  the track is no longer updated);
- older still it is forgotten, and for ``hold_time`` more the robot proceeds carefully
  (``Scene.careful``: the node caps its speed).

A new pose makes the track live again at once. In lockstep every state set carries one
stamp and is planned for at once, so nothing ages.
Headings are unwrapped against the last one handed to the planner: a pose quaternion gives
them in (-pi, pi], the planner needs them continuous.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
import re
from typing import Sequence

from legible_nav.core.datatypes import Observation, Wall
from legible_nav.core.planar import unwrap_yaw
from legible_nav.core.prediction import (constant_velocity_state, constant_velocity_states,
                                         inferred_goal)
import numpy as np


NS_PER_S = 1e9


@dataclass(frozen=True)
class PlanarVelocity:
    """The linear velocity of a twist (m/s): a world velocity, or one in the body frame."""

    vx: float
    vy: float
    world_frame: bool

    def forward_speed(self, yaw: float) -> float:
        """Return the speed along heading yaw: a world velocity's projection, else vx."""
        if self.world_frame:
            return self.vx * math.cos(yaw) + self.vy * math.sin(yaw)
        return self.vx


@dataclass
class Track:
    """The latest valid inputs of one tracked agent (a human or a peripheral agent)."""

    xy_yaw: tuple[float, float, float] | None = None
    pose_stamp: int | None = None          # header stamp, ns
    pose_received: int | None = None       # node clock, ns
    velocity: PlanarVelocity | None = None
    twist_stamp: int | None = None
    goal: np.ndarray | None = None
    yaw_used: float | None = None          # last unwrapped yaw handed to the planner

    def state(self) -> np.ndarray:
        """[x, y, yaw, v] with the yaw unwrapped against the last one used (v = 0 unknown)."""
        x, y, yaw = self.xy_yaw
        yaw = unwrap_yaw(yaw, self.yaw_used)
        v = 0.0 if self.velocity is None else self.velocity.forward_speed(yaw)
        return np.array([x, y, yaw, v])


# What a track is, by its age (TrackAgeing.stage).
MODELLED = 'modelled'                    # a human in IBR
CONSTANT_VELOCITY = 'constant_velocity'  # a peripheral agent
HELD = 'held'                            # an obstacle where it was last seen
CAREFUL = 'careful'                      # forgotten; the robot still proceeds carefully
FORGOTTEN = 'forgotten'

# How the planner names an agent in its messages (Scene.track_ids maps them to track ids).
PLANNER_LABEL = re.compile(r'\b(?:human|peripheral|obstacle)_\d+\b')


@dataclass(frozen=True)
class TrackAgeing:
    """How a track ages: its stage and held radius by age (s), the same for every id."""

    human_timeout: float             # older: constant velocity
    human_drop_timeout: float        # older: held as an obstacle
    hold_time: float                 # held this long, then this long a careful period
    hold_growth: float               # m/s: a held obstacle's radius grows by this
    person_radius: float             # m: a held obstacle's radius at human_timeout
    lockstep: bool = False           # every input of a state set is of the same instant

    def stage(self, age: float, peripheral: bool = False) -> str:
        """Return what a track of this age is (a peripheral agent is never modelled)."""
        if age <= self.human_timeout and not peripheral:
            return MODELLED
        if age <= self.human_drop_timeout:
            return CONSTANT_VELOCITY
        if age <= self.human_drop_timeout + self.hold_time:
            return HELD
        if age <= self.human_drop_timeout + 2.0 * self.hold_time:
            return CAREFUL
        return FORGOTTEN

    def held_radius(self, age: float) -> float:
        """Return a held obstacle's radius (m): a person's and how far one may have walked."""
        return self.person_radius + self.hold_growth * max(0.0, age - self.human_timeout)


@dataclass(frozen=True)
class Scene:
    """One Observation and the agent ids in it."""

    observation: Observation
    modelled: list[str]              # ids of observation.human_states, in order
    peripheral: dict[str, np.ndarray] = field(default_factory=dict)   # id -> state now
    held: dict[str, np.ndarray] = field(default_factory=dict)   # id -> obstacle [x, y, r]
    careful: list[str] = field(default_factory=list)   # forgotten ids still making it careful

    def track_ids(self, labels: Sequence[str]) -> list[str]:
        """
        Return the track ids of the planner's labels ('human_0', 'peripheral_1', 'obstacle_2').

        The labels index the observation's humans, peripheral agents and obstacles, which
        are the modelled, peripheral and held tracks in order; a label that is not one of
        them is kept as it is.
        """
        groups = {'human': self.modelled, 'peripheral': list(self.peripheral),
                  'obstacle': list(self.held)}
        out = []
        for label in labels:
            kind, _, index = label.rpartition('_')
            ids = groups.get(kind, [])
            out.append(ids[int(index)] if index.isdigit() and int(index) < len(ids) else label)
        return out

    def named(self, text: str) -> str:
        """Return the planner's text (a diagnostics message) with its labels as track ids."""
        return PLANNER_LABEL.sub(lambda label: self.track_ids([label[0]])[0], text)

    def peripheral_predictions(self, horizon: int, dt: float) -> dict[str, np.ndarray]:
        """Return every peripheral agent's (horizon + 1, 4) constant-velocity states."""
        states = constant_velocity_states(np.array(list(self.peripheral.values())), horizon, dt)
        return dict(zip(self.peripheral, states))


class LatestInputs:
    """The latest valid odometry, goal and agent tracks of the planner node."""

    def __init__(self, human_ids: Sequence[str], peripheral_ids: Sequence[str] = ()) -> None:
        self.human_ids = list(human_ids)
        self.peripheral_ids = list(peripheral_ids)
        self.robot_state: np.ndarray | None = None   # [x, y, yaw, v] of the last odometry
        self.odom_stamp: int | None = None           # header stamp, ns
        self.odom_received: int | None = None        # node clock, ns
        self.robot_yaw_used: float | None = None
        self.goal: np.ndarray | None = None          # [x, y, heading]
        self.tracks = {name: Track() for name in self.agent_ids}

    @property
    def agent_ids(self) -> list[str]:
        """Every tracked id: the humans, then the peripheral agents."""
        return self.human_ids + self.peripheral_ids

    def set_odometry(self, state: np.ndarray, stamp_ns: int, received_ns: int) -> None:
        """Keep the robot's [x, y, yaw, v], its header stamp and when it arrived."""
        self.robot_state = state
        self.odom_stamp = stamp_ns
        self.odom_received = received_ns

    def set_pose(self, name: str, xy_yaw: tuple[float, float, float], stamp_ns: int,
                 received_ns: int) -> None:
        """Keep an agent's pose, its header stamp and when it arrived."""
        track = self.tracks[name]
        track.xy_yaw = xy_yaw
        track.pose_stamp = stamp_ns
        track.pose_received = received_ns

    def set_velocity(self, name: str, velocity: PlanarVelocity, stamp_ns: int) -> None:
        """Keep an agent's velocity and its header stamp."""
        track = self.tracks[name]
        track.velocity = velocity
        track.twist_stamp = stamp_ns

    def odometry_age(self, now_ns: int) -> float:
        """Return how long ago (s) the last odometry arrived."""
        return (now_ns - self.odom_received) / NS_PER_S

    def goal_distance(self) -> float:
        """Return the robot's distance (m) to its goal."""
        return float(np.hypot(*(self.robot_state[:2] - self.goal[:2])))

    def complete_state_stamp(self) -> int | None:
        """Return the odometry stamp when every track's pose and twist carry it, else None."""
        stamp = self.odom_stamp
        if stamp is None:
            return None
        for track in self.tracks.values():
            if track.pose_stamp != stamp or track.twist_stamp != stamp:
                return None
        return stamp

    def human_goals(self, names: Sequence[str]) -> dict[str, np.ndarray]:
        """Return the goals that arrived for the named agents (those without one left out)."""
        return {n: self.tracks[n].goal for n in names if self.tracks[n].goal is not None}

    def observation(self, now_ns: int, ageing: TrackAgeing,
                    walls: Sequence[Wall] = ()) -> Scene:
        """
        Build the core's Observation from the latest inputs (odometry and goal needed).

        Marks the headings it hands over as used (the next ones are unwrapped against them).
        """
        robot = self.robot_state.copy()
        robot[2] = unwrap_yaw(robot[2], self.robot_yaw_used)
        self.robot_yaw_used = float(robot[2])
        humans, goals, names = [], [], []
        peripheral: dict[str, np.ndarray] = {}
        held: dict[str, np.ndarray] = {}
        careful: list[str] = []
        for name in self.agent_ids:
            track = self.tracks[name]
            if track.xy_yaw is None:
                continue
            age = 0.0 if ageing.lockstep else (now_ns - track.pose_received) / NS_PER_S
            stage = ageing.stage(age, peripheral=name in self.peripheral_ids)
            if stage == MODELLED:
                state = track.state()
                track.yaw_used = float(state[2])
                humans.append(state)
                goals.append(track.goal if track.goal is not None else inferred_goal(state))
                names.append(name)
            elif stage == CONSTANT_VELOCITY:
                # Where it would be now at constant velocity.
                state = track.state()
                track.yaw_used = float(state[2])
                peripheral[name] = constant_velocity_state(state, age)
            elif stage == HELD:
                held[name] = np.array([*track.xy_yaw[:2], ageing.held_radius(age)])
            elif stage == CAREFUL:
                careful.append(name)
        obs = Observation(
            robot_state=robot, robot_goal=self.goal.copy(),
            human_states=np.array(humans).reshape(-1, 4),
            human_goals=np.array(goals).reshape(len(humans), 3) if humans else None,
            peripheral_states=np.array(list(peripheral.values())).reshape(-1, 4),
            walls=walls, obstacles=np.array(list(held.values())).reshape(-1, 3))
        return Scene(obs, names, peripheral, held, careful)
