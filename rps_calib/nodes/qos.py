"""The QoS profiles of the suite, defined once: nodes, demo, tests, recorder and replay.

Topics and who uses which profile:

* :data:`LATCHED` (reliable, transient local, depth 1): state a late subscriber must get,
  the active parameter set on ``/rps/kinematic_parameters``, the driver statistics.
* :data:`RELIABLE` (reliable, volatile, depth 100): the nodes' event streams, probe contact,
  true focus, measurement records (publishers and the nodes' own subscriptions).
* :data:`RECORDS` (reliable, volatile, depth 1000): a consumer that keeps a whole record
  stream (``/rps/measurements`` in the demo, the test harness): deep, so nothing is lost
  while its executor falls behind; :func:`reliable` for another depth (the calibration
  node's ``measurement_depth``).
* :data:`SENSOR` (rclpy's sensor-data profile: best effort, depth 5): ``/joint_states``;
  :data:`ACTION_STATUS`: an action's goal status (the recorder watches the campaigns').

:func:`to_rclpy_qos` / :func:`from_rclpy_qos` convert between these and the file format's
:class:`~rps_calib.io.bag.QosProfile` (the bag layer stays free of rclpy); :func:`request`
is what the recorder asks of the publishers it found.
"""
from rclpy.duration import Duration
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy,
                       qos_profile_action_status_default, qos_profile_sensor_data, QoSProfile,
                       ReliabilityPolicy)

from rps_calib.io.bag import QosProfile

#: Depth used when a recorded profile does not say (rmw_qos_profile_default), and the
#: depth the recorder asks for.
DEFAULT_DEPTH = 10


def reliable(depth, latched=False):
    """A reliable keep-last profile of ``depth`` (volatile, or transient local if latched)."""
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched else
                                  DurabilityPolicy.VOLATILE))


#: The latched state profile (the active parameter set): a late subscriber gets it.
LATCHED = reliable(1, latched=True)
#: Reliable event streams (probe contact, true focus, measurement records).
RELIABLE = reliable(100)
#: A consumer keeping a whole record stream (demo, tests).
RECORDS = reliable(1000)
#: Sensor data (``/joint_states``): best effort, depth 5.
SENSOR = qos_profile_sensor_data
#: An action's goal status topic (what rclpy's action servers offer).
ACTION_STATUS = qos_profile_action_status_default


def request(reliable_offer, latched_offer):
    """The profile a recorder asks of a topic's publishers: reliable if every publisher
    offers it, else best effort (a best-effort offer matches only that); transient local
    if every publisher is latched; depth :data:`DEFAULT_DEPTH`."""
    return QoSProfile(depth=DEFAULT_DEPTH,
                      reliability=(ReliabilityPolicy.RELIABLE if reliable_offer else
                                   ReliabilityPolicy.BEST_EFFORT),
                      durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched_offer else
                                  DurabilityPolicy.VOLATILE))


_POLICIES = {
    'history': HistoryPolicy,
    'reliability': ReliabilityPolicy,
    'durability': DurabilityPolicy,
    'liveliness': LivelinessPolicy,
}
_DURATIONS = ('deadline', 'lifespan', 'liveliness_lease_duration')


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
