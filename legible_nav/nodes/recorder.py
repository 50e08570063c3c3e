"""
``recorder``: rosbag2 recording of the listed topics where ``ros2 bag record`` is absent.

Each listed topic is subscribed to as soon as a publisher of it appears in the ROS graph,
with ``raw=True``, so the bag holds the CDR bytes exactly as they came over DDS. The
subscription's QoS is adapted to the publishers, as ``ros2 bag record`` does: reliable if
every publisher is reliable (else best effort, the only setting that matches a best-effort
publisher), transient-local if every publisher offers it (so latched messages published
before the recorder started are recorded too). A publisher that appears later and needs a
weaker setting gets the subscription re-created. Messages are stamped with their receive
time from the node clock (simulated time with ``use_sim_time``; 0 until the first
``/clock``).

SIGINT and SIGTERM close the bag (MCAP summary + ``metadata.yaml``); the node logs the bag
path and per-topic message counts. A SIGKILL (or a crash, or power loss) loses what came
after the last flushed chunk: up to ``flush_period`` plus the 0.25 s flush check (what
was measured is in docs/reliability.md), and leaves no ``metadata.yaml``;
``python -m legible_nav bag recover DIR`` copies every complete message into a closed bag
``DIR_recovered`` with its ``metadata.yaml`` (the killed directory is left as it was).

Parameters: ``topics`` (string array; relative names resolve in the node's namespace and
follow remaps), ``output`` (bag directory, default ``bags/run_<UTC time>``; an existing
path is refused), ``discovery_period`` (s), ``flush_period`` (s), ``queue_depth``,
``scan_every``: of each sensor_msgs/LaserScan topic only the first message and then one in
``scan_every`` is written (1, the default, writes every scan; a 360-beam scan is about
1.5 kB, 15 kB/s at 10 Hz), counted as they arrive, so what the recorder missed is not
counted; the closing log line gives the messages written.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timezone
import importlib
from pathlib import Path
from typing import Any

from legible_nav.core.params import check_range
from legible_nav.nodes.common import run_node
from legible_nav.nodes.node_tools import declare
from legible_nav.recording.bag_errors import BagError
from legible_nav.recording.bag_types import is_known_type, make_qos, type_hash
from legible_nav.recording.bag_writer import BagWriter, DEFAULT_FLUSH_PERIOD_S
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import NameValidationException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription
from rclpy.topic_endpoint_info import TopicEndpointInfo
from rosbags.interfaces import Qos


#: What a closed-loop run publishes (the planner's topics are listed in README.md, "Running
#: it on a robot"); relative names resolve in the recorder's namespace.
DEFAULT_TOPICS = [
    'odom', 'goal_pose', 'cmd_vel', 'local_plan', 'markers', '/diagnostics', '/clock',
    'human/pose', 'human/twist', 'human/odom', 'human/goal_pose', 'human/cmd_vel',
    'human/predicted_path', 'episode/metrics', 'scan', 'costmap', 'plan',
]
#: The type ``scan_every`` throttles.
SCAN_TYPE = 'sensor_msgs/msg/LaserScan'


def default_output() -> str:
    """``bags/run_<UTC timestamp>`` relative to the working directory."""
    return f'bags/run_{datetime.now(timezone.utc):%Y%m%dT%H%M%SZ}'


def subscription_policies(
        publishers: list[tuple[ReliabilityPolicy, DurabilityPolicy]],
) -> tuple[ReliabilityPolicy, DurabilityPolicy]:
    """
    Return the strictest (reliability, durability) every given publisher can serve.

    A reliable subscription gets nothing from a best-effort publisher, and a transient-local
    one nothing from a volatile publisher, so each stricter setting needs all publishers.
    """
    reliable = bool(publishers) and all(r == ReliabilityPolicy.RELIABLE for r, _ in publishers)
    latched = bool(publishers) and all(
        d == DurabilityPolicy.TRANSIENT_LOCAL for _, d in publishers)
    return (ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def _policy_name(policy: Any) -> str:
    return str(getattr(policy, 'name', 'unknown')).lower()


def bag_qos(profile: QoSProfile) -> Qos:
    """Convert a publisher's offered QoS (from the graph) to the bag's description."""
    def known(value: Any, allowed: tuple[str, ...]) -> str:
        name = _policy_name(value)
        return name if name in allowed else 'unknown'

    return make_qos(
        known(profile.reliability, ('system_default', 'reliable', 'best_effort',
                                    'best_available')),
        known(profile.durability, ('system_default', 'transient_local', 'volatile',
                                   'best_available')),
        history=known(profile.history, ('system_default', 'keep_last', 'keep_all')),
        depth=max(0, int(profile.depth)),
        deadline_ns=profile.deadline.nanoseconds,
        lifespan_ns=profile.lifespan.nanoseconds,
        liveliness=known(profile.liveliness, ('system_default', 'automatic',
                                              'manual_by_topic', 'best_available')),
        liveliness_lease_duration_ns=profile.liveliness_lease_duration.nanoseconds,
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions))


def _message_class(msgtype: str) -> type:
    """Import the Python class of 'pkg/msg/Name' (rclpy needs it even for raw subscriptions)."""
    package, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


@dataclass
class _Recording:
    """One topic being recorded."""

    msgtype: str
    subscription: Subscription
    reliability: ReliabilityPolicy
    durability: DurabilityPolicy
    every: int = 1              # write one message in this many
    received: int = 0


@dataclass(frozen=True)
class RecorderSettings:
    """Every parameter of the recorder, checked (built by ``declare_settings``)."""

    topics: tuple[str, ...]        # as given: the node resolves them
    output: str                    # '' = default_output()
    discovery_period: float
    flush_period: float
    queue_depth: int
    scan_every: int = 1            # of LaserScan topics: write one message in this many


def declare_settings(node: Node) -> RecorderSettings:
    """Declare every parameter of the recorder, one after the other, and check each."""
    topics = declare(node, 'topics', list(DEFAULT_TOPICS),
                     'topics to record; relative names resolve in the node namespace')
    output = declare(node, 'output', '',
                     "bag directory to create (empty: 'bags/run_<UTC time>')")
    discovery_period = declare(node, 'discovery_period', 0.5,
                               'seconds between looks for new publishers', low=0.0, high=60.0,
                               low_open=True)
    check_range('discovery_period', discovery_period, 0.0, 60.0, low_open=True,
                number_format='g')
    flush_period = declare(node, 'flush_period', DEFAULT_FLUSH_PERIOD_S,
                           'seconds of data a crash may lose at most', low=0.0, high=600.0,
                           low_open=True)
    check_range('flush_period', flush_period, 0.0, 600.0, low_open=True, number_format='g')
    queue_depth = declare(node, 'queue_depth', 100, 'subscription queue per topic (messages)',
                          low=1, high=100000)
    scan_every = declare(node, 'scan_every', 1, 'of each sensor_msgs/LaserScan topic write '
                         'the first message, then one in this many (1 = every scan)', low=1,
                         high=100000)
    if not topics or not all(isinstance(t, str) and t for t in topics):
        raise ValueError(f'parameter topics = {list(topics or [])!r}: list at least one '
                         'topic name')
    return RecorderSettings(tuple(topics), output, discovery_period, flush_period,
                            queue_depth, scan_every)


class RecorderNode(Node):
    """Subscribe to the listed topics as they appear and write them to a rosbag2 directory."""

    def __init__(self) -> None:
        super().__init__('recorder')
        settings = declare_settings(self)
        topics, output = settings.topics, settings.output
        self.discovery_period = settings.discovery_period
        flush_period = settings.flush_period
        self.queue_depth = settings.queue_depth
        self.scan_every = settings.scan_every
        self.topics: list[str] = []
        for name in topics:
            try:
                resolved = self.resolve_topic_name(name)
            except (NameValidationException, RuntimeError, ValueError) as err:
                raise ValueError(f'parameter topics: {name!r} is not a valid topic name '
                                 f'({err})') from None
            if resolved not in self.topics:
                self.topics.append(resolved)
        self.output = Path(output or default_output())
        if self.output.exists():
            raise ValueError(f'parameter output = {str(self.output)!r}: that path exists '
                             'already; the recorder never overwrites a bag (choose a new '
                             'directory or remove the old one)')
        try:
            self.bag = BagWriter(self.output, flush_period_s=flush_period)
        except (BagError, OSError) as err:
            raise ValueError(f'parameter output = {str(self.output)!r}: cannot create the '
                             f'bag: {err}') from None
        self._recordings: dict[str, _Recording] = {}
        self._skipped: dict[str, str] = {}
        self._write_failed: set[str] = set()
        try:
            # Steady clock: with use_sim_time a paused /clock must not stop discovery/flush.
            steady = Clock(clock_type=ClockType.STEADY_TIME)
            self.create_timer(self.discovery_period, self._discover, clock=steady)
            self.create_timer(min(0.25, flush_period / 2), self.bag.flush_if_due, clock=steady)
            self.get_logger().info(f'recording {len(self.topics)} topics to {self.output}: '
                                   + ', '.join(self.topics))
            self._discover()
        except BaseException:
            self.bag.close()
            raise

    # --- discovery -------------------------------------------------------------------------

    def _discover(self) -> None:
        """Subscribe to listed topics that now have publishers; adapt QoS to new ones."""
        if self.bag.closed:
            return
        graph = dict(self.get_topic_names_and_types())
        for topic in self.topics:
            if topic in self._skipped or topic not in graph:
                continue
            recording = self._recordings.get(topic)
            types = graph[topic]
            msgtype = recording.msgtype if recording else types[0]
            if len(types) > 1 and recording is None:
                self.get_logger().warning(f'{topic} is published with several types {types}; '
                                          f'recording {msgtype} only')
            infos = [i for i in self.get_publishers_info_by_topic(topic)
                     if i.topic_type == msgtype]
            if not infos:
                continue
            reliability, durability = subscription_policies(
                [(i.qos_profile.reliability, i.qos_profile.durability) for i in infos])
            if recording is None:
                self._start(topic, msgtype, infos, reliability, durability)
            elif ((recording.reliability == ReliabilityPolicy.RELIABLE
                   and reliability != ReliabilityPolicy.RELIABLE)
                  or (recording.durability == DurabilityPolicy.TRANSIENT_LOCAL
                      and durability != DurabilityPolicy.TRANSIENT_LOCAL)):
                # A new publisher cannot serve the current subscription: it would be ignored.
                self.get_logger().info(
                    f'{topic}: a new publisher offers {_policy_name(reliability)}/'
                    f'{_policy_name(durability)}; re-subscribing to match it')
                self.destroy_subscription(recording.subscription)
                recording.subscription = self._subscribe(topic, msgtype, reliability,
                                                         durability)
                recording.reliability, recording.durability = reliability, durability

    def _start(self, topic: str, msgtype: str, infos: list[TopicEndpointInfo],
               reliability: ReliabilityPolicy, durability: DurabilityPolicy) -> None:
        if not is_known_type(msgtype):
            self._skip(topic, f'its type {msgtype} is not in the ROS 2 Jazzy typestore of '
                              'rosbags, so the bag could not describe it')
            return
        advertised = str(infos[0].topic_type_hash)
        if advertised.startswith('RIHS') and advertised != type_hash(msgtype):
            self.get_logger().warning(
                f'{topic}: the publisher advertises type hash {advertised} but the Jazzy '
                f'definition of {msgtype} hashes to {type_hash(msgtype)}; recording the '
                'bytes anyway (decoding them may fail)')
        try:
            subscription = self._subscribe(topic, msgtype, reliability, durability)
        except (ImportError, AttributeError, ValueError) as err:
            self._skip(topic, f'the Python message package for {msgtype} is not importable '
                              f'({err})')
            return
        self.bag.add_topic(topic, msgtype, offered_qos=[bag_qos(i.qos_profile) for i in infos])
        every = self.scan_every if msgtype == SCAN_TYPE else 1
        self._recordings[topic] = _Recording(msgtype, subscription, reliability, durability,
                                             every)
        thinned = f', one message in {every}' if every > 1 else ''
        self.get_logger().info(f'recording {topic} ({msgtype}, {_policy_name(reliability)}, '
                               f'{_policy_name(durability)}{thinned})')

    def _skip(self, topic: str, reason: str) -> None:
        self._skipped[topic] = reason
        self.get_logger().error(f'not recording {topic}: {reason}')

    def _subscribe(self, topic: str, msgtype: str, reliability: ReliabilityPolicy,
                   durability: DurabilityPolicy) -> Subscription:
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.queue_depth,
                         reliability=reliability, durability=durability)
        return self.create_subscription(
            _message_class(msgtype), topic, lambda data, t=topic: self._on_message(t, data),
            qos, raw=True)

    # --- recording -------------------------------------------------------------------------

    def _on_message(self, topic: str, data: bytes) -> None:
        if self.bag.closed:
            return
        recording = self._recordings.get(topic)
        if recording is not None and recording.every > 1:
            recording.received += 1
            if (recording.received - 1) % recording.every:
                return
        try:
            self.bag.write(topic, self.get_clock().now().nanoseconds, data)
        except Exception as err:  # noqa: B902 - keep recording the other topics
            if topic not in self._write_failed:
                self._write_failed.add(topic)
                self.get_logger().error(f'cannot write a {topic} message to {self.output}: '
                                        f'{err}')

    def close_bag(self) -> dict[str, int]:
        """Close the bag (idempotent) and log where it is and what it holds."""
        if self.bag.closed:
            return self.bag.counts
        counts = self.bag.close()
        total = sum(counts.values())
        per_topic = ', '.join(f'{t}: {n}' for t, n in counts.items()) or 'no topic appeared'
        self.get_logger().info(f'bag closed: {self.output} ({total} messages; {per_topic})')
        missing = [t for t in self.topics if t not in counts and t not in self._skipped]
        if missing:
            self.get_logger().info('never published: ' + ', '.join(missing))
        return counts

    def destroy_node(self) -> None:
        """Close the bag first, so nothing arrives after metadata.yaml is written."""
        try:
            self.close_bag()
        finally:
            super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Console entry point ``recorder``."""
    return run_node(RecorderNode, args, declare_settings)


if __name__ == '__main__':
    raise SystemExit(main())
