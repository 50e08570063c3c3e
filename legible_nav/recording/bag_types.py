"""
What a bag says about its messages: definitions, RIHS01 type hashes and publisher QoS.

The definitions are those of rosbags' ROS 2 Jazzy typestore, whose type hashes equal the ones
rclpy Jazzy advertises for every type the nodes publish (checked by test/test_bags.py), so a
bag written with them decodes in ``ros2 bag``, Foxglove, ``rosbags`` and the ``mcap`` readers.
"""

from __future__ import annotations

from typing import Any

from legible_nav.recording.bag_errors import UnknownMessageTypeError
from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)
from rosbags.typesys import get_types_from_msg, get_typestore, Stores


#: rosbags' ROS 2 Jazzy typestore: the message definitions the bags carry.
JAZZY_TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def is_known_type(msgtype: str) -> bool:
    """Whether the Jazzy typestore defines msgtype (e.g. ``'nav_msgs/msg/Odometry'``)."""
    return msgtype in JAZZY_TYPESTORE.fielddefs


def type_hash(msgtype: str) -> str:
    """Return the RIHS01 type hash of msgtype in the Jazzy typestore (as rclpy prints it)."""
    require_known_type(msgtype)
    return JAZZY_TYPESTORE.hash_rihs01(msgtype)


def require_known_type(msgtype: str) -> None:
    """Raise UnknownMessageTypeError unless the Jazzy typestore defines msgtype."""
    if not is_known_type(msgtype):
        raise UnknownMessageTypeError(
            f'message type {msgtype!r} is not in the ROS 2 Jazzy typestore of rosbags; '
            "expected a name like 'nav_msgs/msg/Odometry' from a standard interface package")


def definition_hash(msgtype: str, msgdef: str) -> str:
    """Return the RIHS01 hash of msgtype as defined by the ros2msg text msgdef (from a bag)."""
    if is_known_type(msgtype) and \
            JAZZY_TYPESTORE.generate_msgdef(msgtype, ros_version=2)[0] == msgdef:
        return JAZZY_TYPESTORE.hash_rihs01(msgtype)
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(msgdef, msgtype))
    return store.hash_rihs01(msgtype)


def _qos_time(nanoseconds: int) -> QosTime:
    return QosTime(int(nanoseconds) // 1_000_000_000, int(nanoseconds) % 1_000_000_000)


def make_qos(reliability: str = 'reliable', durability: str = 'volatile', *,
             history: str = 'keep_last', depth: int = 10, deadline_ns: int = 0,
             lifespan_ns: int = 0, liveliness: str = 'automatic',
             liveliness_lease_duration_ns: int = 0,
             avoid_ros_namespace_conventions: bool = False) -> Qos:
    """
    Describe one publisher's offered QoS for ``offered_qos_profiles`` in the bag.

    Policy names are the lower-case rosbag2 names (``'reliable'``, ``'best_effort'``,
    ``'transient_local'``, ``'volatile'``, ``'keep_last'``, ``'keep_all'``, ...); durations
    are nanoseconds, 0 meaning the ROS default (unset).
    """
    def policy(enum: Any, name: str, what: str) -> Any:
        try:
            return enum[name.upper()]
        except KeyError:
            allowed = ', '.join(m.name.lower() for m in enum)
            raise ValueError(f'QoS {what} {name!r} is not one of: {allowed}') from None

    if depth < 0:
        raise ValueError(f'QoS depth must be >= 0, got {depth}')
    return Qos(policy(QosHistory, history, 'history'), int(depth),
               policy(QosReliability, reliability, 'reliability'),
               policy(QosDurability, durability, 'durability'),
               _qos_time(deadline_ns), _qos_time(lifespan_ns),
               policy(QosLiveliness, liveliness, 'liveliness'),
               _qos_time(liveliness_lease_duration_ns), bool(avoid_ros_namespace_conventions))
