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

Besides the fixed ids, tracks come and go at run time (``add_track``, ``remove_track``: the
node's people discovery). With a ``PeopleSelection`` the observation models at most its
``max_modelled`` of the fresh tracks, those that interact most with the robot's plan, and
predicts at most ``max_peripheral`` more at constant velocity (``core.selection``); the
Scene says who was beyond the caps.

Headings are unwrapped against the last one handed to the planner: a pose quaternion gives
them in (-pi, pi], the planner needs them continuous.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
import re
from typing import Sequence

from legible_nav.core import dynamics
from legible_nav.core.datatypes import Observation, Wall
from legible_nav.core.planar import unwrap_yaw
from legible_nav.core.prediction import (constant_velocity_state, constant_velocity_states,
                                         inferred_goal)
from legible_nav.core.selection import PeopleSelection, robot_path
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
    over_cap: list[str] = field(default_factory=list)  # fresh, not modelled: max_modelled
    beyond_caps: list[str] = field(default_factory=list)   # in no role: too many people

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
        self.discovered: list[str] = []               # ids added at run time
        self.tracks = {name: Track() for name in self.agent_ids}

    @property
    def agent_ids(self) -> list[str]:
        """Every tracked id: the humans, those added at run time, the peripheral agents."""
        return self.human_ids + self.discovered + self.peripheral_ids

    def add_track(self, name: str) -> None:
        """Track a human that appeared at run time (a track already there is kept)."""
        if name not in self.tracks:
            self.tracks[name] = Track()
            self.discovered.append(name)

    def remove_track(self, name: str) -> None:
        """Forget a track added at run time."""
        if name in self.discovered:
            self.discovered.remove(name)
            del self.tracks[name]

    def set_odometry(self, state: np.ndarray, stamp_ns: int, received_ns: int) -> None:
        """Keep the robot's [x, y, yaw, v], its header stamp and when it arrived."""
        self.robot_state = state
        self.odom_stamp = stamp_ns
        self.odom_received = received_ns

    def set_pose(self, name: str, xy_yaw: tuple[float, float, float], stamp_ns: int,
                 received_ns: int) -> float:
        """Keep an agent's pose, its stamp and when it arrived; return how far (m) it moved."""
        track = self.tracks[name]
        moved = 0.0 if track.xy_yaw is None else math.hypot(xy_yaw[0] - track.xy_yaw[0],
                                                            xy_yaw[1] - track.xy_yaw[1])
        track.xy_yaw = xy_yaw
        track.pose_stamp = stamp_ns
        track.pose_received = received_ns
        return moved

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
        """
        Return the odometry stamp when every fixed track's pose and twist carry it, else None.

        Tracks added at run time are not waited for (nobody says when one is complete).
        """
        stamp = self.odom_stamp
        if stamp is None:
            return None
        for name in self.human_ids + self.peripheral_ids:
            track = self.tracks[name]
            if track.pose_stamp != stamp or track.twist_stamp != stamp:
                return None
        return stamp

    def human_goals(self, names: Sequence[str]) -> dict[str, np.ndarray]:
        """Return the goals that arrived for the named agents (those without one left out)."""
        return {n: self.tracks[n].goal for n in names if self.tracks[n].goal is not None}

    def observation(self, now_ns: int, ageing: TrackAgeing, walls: Sequence[Wall] = (),
                    selection: PeopleSelection | None = None,
                    robot_plan: np.ndarray | None = None, ahead_s: float = 0.0,
                    yaw_rate: float = 0.0) -> Scene:
        """
        Build the core's Observation from the latest inputs (odometry and goal needed).

        Marks the headings it hands over as used (the next ones are unwrapped against them).
        With a selection, its caps decide who is modelled and who is predicted, ranked
        against robot_plan (the robot's last planned states, None: straight ahead).

        In real time every state is carried forward from when it arrived to ``ahead_s``
        after now, when the command planned from it takes effect: the robot at its speed
        and the commanded ``yaw_rate`` (the base is executing that command), each agent at
        constant velocity. In lockstep the states are the stamp's own.
        """
        robot = self.robot_state.copy()
        robot[2] = unwrap_yaw(robot[2], self.robot_yaw_used)
        self.robot_yaw_used = float(robot[2])
        if not ageing.lockstep:
            elapsed = (now_ns - self.odom_received) / NS_PER_S + ahead_s
            robot = np.array(dynamics.step_scalar(robot, (yaw_rate, 0.0), elapsed))
        fresh: dict[str, np.ndarray] = {}
        peripheral: dict[str, np.ndarray] = {}
        held: dict[str, np.ndarray] = {}
        careful: list[str] = []
        for name in self.agent_ids:
            track = self.tracks[name]
            if track.xy_yaw is None:
                continue
            age = 0.0 if ageing.lockstep else (now_ns - track.pose_received) / NS_PER_S
            stage = ageing.stage(age, peripheral=name in self.peripheral_ids)
            ahead = 0.0 if ageing.lockstep else age + ahead_s
            if stage == MODELLED:
                state = track.state()
                track.yaw_used = float(state[2])
                fresh[name] = constant_velocity_state(state, ahead)
            elif stage == CONSTANT_VELOCITY:
                # where it would be when the command takes effect, at constant velocity
                state = track.state()
                track.yaw_used = float(state[2])
                peripheral[name] = constant_velocity_state(state, ahead)
            elif stage == HELD:
                held[name] = np.array([*track.xy_yaw[:2], ageing.held_radius(age)])
            elif stage == CAREFUL:
                careful.append(name)
        over_cap: list[str] = []
        beyond: list[str] = []
        if selection is not None and fresh.keys() | peripheral.keys():
            path = robot_path(robot, robot_plan, selection.horizon, selection.dt)
            choice = selection.choose(path, fresh, peripheral)
            now = {**fresh, **peripheral}
            fresh = {name: fresh[name] for name in choice.modelled}
            peripheral = {name: now[name] for name in choice.peripheral}
            over_cap, beyond = choice.over_cap, choice.left_out
        names = list(fresh)
        humans = list(fresh.values())
        goals = [self.tracks[n].goal if self.tracks[n].goal is not None else inferred_goal(s)
                 for n, s in fresh.items()]
        obs = Observation(
            robot_state=robot, robot_goal=self.goal.copy(),
            human_states=np.array(humans).reshape(-1, 4),
            human_goals=np.array(goals).reshape(len(humans), 3) if humans else None,
            peripheral_states=np.array(list(peripheral.values())).reshape(-1, 4),
            walls=walls, obstacles=np.array(list(held.values())).reshape(-1, 3))
        return Scene(obs, names, peripheral, held, careful, over_cap, beyond)


#: The topics of a person under the people namespace, by the last token, and their types.
PERSON_TOPICS = {'pose': 'geometry_msgs/msg/PoseStamped',
                 'twist': 'geometry_msgs/msg/TwistStamped',
                 'goal_pose': 'geometry_msgs/msg/PoseStamped'}
#: A person's id: one ROS name token.
PERSON_ID = re.compile(r'[A-Za-z_][A-Za-z0-9_]*')


@dataclass(frozen=True)
class GraphPeople:
    """The people a graph shows under a namespace, and the topics that do not fit."""

    alive: list[str]                       # ids whose pose has a publisher of its type
    problems: list[str]                    # what is ignored, and why


def people_in_graph(prefix: str, publisher_types: dict[str, list[str]]) -> GraphPeople:
    """
    Return the people under prefix ('/people/') from {topic: its publishers' types}.

    A person is <prefix><id>/pose with a PoseStamped publisher; a person topic with a
    publisher of another type, or an id that is not a name token, is a problem (ignored).
    """
    alive, problems = [], []
    for topic in sorted(publisher_types):
        if not topic.startswith(prefix):
            continue
        person, _, kind = topic[len(prefix):].rpartition('/')
        expected = PERSON_TOPICS.get(kind)
        if expected is None or '/' in person:
            continue          # not a person's topic (its predicted_path, say)
        if not PERSON_ID.fullmatch(person):
            problems.append(f'{topic}: {person!r} is not a name token')
            continue
        types = publisher_types[topic]
        wrong = sorted(set(types) - {expected})
        if wrong:
            problems.append(f'{topic} has a publisher of {", ".join(wrong)}, not {expected}')
        if kind == 'pose' and expected in types:
            alive.append(person)
    return GraphPeople(alive, problems)


#: Graph checks after which people discovery counts as settled although each found someone
#: new (a tracker making ids all the time): the longest the robot is held at the start.
SETTLE_CHECKS_MAX = 5


@dataclass
class DiscoverySettling:
    """
    Whether people discovery has settled, so the robot does not start blind to people.

    The people's topics show in the ROS graph only as DDS discovery reaches them, which on a
    loaded machine takes more than the first graph check: a robot starting on its goal before
    then drives into people it has not subscribed to yet. Only checks made once odometry is
    in count (the robot's own base and the people tracker often start together). Settled,
    for good, at the first such check after another that finds no one new, or after
    SETTLE_CHECKS_MAX of them.
    """

    settled: bool = False
    checks: int = 0

    def update(self, new_people: int) -> bool:
        """Count one graph check that found new_people; return True if it settled just now."""
        if self.settled:
            return False
        self.checks += 1
        self.settled = (self.checks >= 2 and new_people == 0) or \
            self.checks >= SETTLE_CHECKS_MAX
        return self.settled


#: m: two tracks nearer than this are at one point (a person tracked twice?).
SAME_POINT_M = 0.05


def overlaps(scene: Scene, collision_radius: float) -> list[str]:
    """Say which people of a scene are within collision_radius of the robot, or at one point."""
    obs = scene.observation
    names = scene.modelled + list(scene.peripheral)
    xy = np.concatenate([obs.human_states[:, :2], obs.peripheral_states[:, :2]])
    out = [f'{names[i]} is {d:.2f} m from the robot, within the collision radius '
           f'{collision_radius:g} m' for i, d in enumerate(np.hypot(*(xy - obs.robot_state[:2]).T))
           if d < collision_radius]
    gaps = np.hypot(*(xy[:, None] - xy[None]).transpose(2, 0, 1))
    out += [f'{names[i]} and {names[j]} are at one point ({gaps[i, j]:.2f} m apart)'
            for i, j in zip(*np.nonzero(np.triu(gaps < SAME_POINT_M, 1)))]
    return out
