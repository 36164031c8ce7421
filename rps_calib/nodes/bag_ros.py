"""Between bags and rclpy: QoS profiles both ways, and message classes by type name.

Shared by the ``recorder`` and ``replay`` nodes (:mod:`rps_calib.io.bag` stays free of
rclpy).
"""
import importlib

from rclpy.duration import Duration
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                       ReliabilityPolicy)

from rps_calib.io.bag import BagError, QosProfile
from rps_calib.io.bag.definitions import split_type_name

_POLICIES = {
    'history': HistoryPolicy,
    'reliability': ReliabilityPolicy,
    'durability': DurabilityPolicy,
    'liveliness': LivelinessPolicy,
}
_DURATIONS = ('deadline', 'lifespan', 'liveliness_lease_duration')
#: Depth used when a recorded profile does not say (rmw_qos_profile_default).
DEFAULT_DEPTH = 10


def to_rclpy_qos(profile):
    """Convert a bag :class:`~rps_calib.io.bag.QosProfile` to an rclpy ``QoSProfile``.

    An ``unknown`` or ``system_default`` history, or a keep_last depth of 0,
    becomes keep_last :data:`DEFAULT_DEPTH`.
    """
    history, depth = profile.history, profile.depth
    if history not in ('keep_last', 'keep_all') or (history == 'keep_last' and depth < 1):
        history, depth = 'keep_last', DEFAULT_DEPTH
    values = {name: _POLICIES[name][getattr(profile, name).upper()]
              for name in ('reliability', 'durability', 'liveliness')}
    for name in _DURATIONS:
        sec, nsec = getattr(profile, name)
        values[name] = Duration(nanoseconds=sec * 1_000_000_000 + nsec)
    return QoSProfile(history=HistoryPolicy[history.upper()], depth=max(depth, 1),
                      avoid_ros_namespace_conventions=profile.avoid_ros_namespace_conventions,
                      **values)


def from_rclpy_qos(qos):
    """Convert an rclpy ``QoSProfile`` (e.g. a discovered offer) to a bag profile."""
    values = {name: getattr(qos, name).name.lower() for name in _POLICIES}
    for name in _DURATIONS:
        nanoseconds = getattr(qos, name).nanoseconds
        values[name] = divmod(nanoseconds, 1_000_000_000)
    return QosProfile(depth=int(qos.depth),
                      avoid_ros_namespace_conventions=bool(qos.avoid_ros_namespace_conventions),
                      **values)


def message_class(type_name):
    """Import the Python message class of ``pkg/msg/Type``.

    Raises
    ------
    BagError
        If the interface package is not installed.
    """
    package, namespace, name = split_type_name(type_name)
    try:
        return getattr(importlib.import_module(f'{package}.{namespace}'), name)
    except (ImportError, AttributeError):
        raise BagError(f'message type {type_name} is not installed here (build the interface '
                       'package and source env.sh)') from None
