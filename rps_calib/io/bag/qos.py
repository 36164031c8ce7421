"""QoS profiles as rosbag2 (metadata version 9) stores them.

rosbag2 on Jazzy writes the QoS profiles offered by a topic's publishers as a
YAML list of mappings whose policies are lower-case strings (``keep_last``,
``reliable``, ``transient_local``, ...) and whose durations are ``{sec, nsec}``
pairs; "infinite" is ``sec: 9223372036, nsec: 854775807`` (RMW_DURATION_INFINITE).
The same YAML goes into ``metadata.yaml`` (as a list) and into the MCAP channel
metadata key ``offered_qos_profiles`` (as a string).  Readers such as rosbags
compare the two, so both are produced here from one :class:`QosProfile`.
"""
from dataclasses import asdict, dataclass

import yaml

#: RMW_DURATION_INFINITE as (sec, nsec).
INFINITE = (9223372036, 854775807)

#: Accepted string values per policy (rmw_qos_*_policy_to_str plus ``unknown``).
POLICY_VALUES = {
    'history': ('keep_last', 'keep_all', 'system_default', 'unknown'),
    'reliability': ('reliable', 'best_effort', 'system_default', 'best_available', 'unknown'),
    'durability': ('volatile', 'transient_local', 'system_default', 'best_available',
                   'unknown'),
    'liveliness': ('automatic', 'manual_by_topic', 'system_default', 'best_available',
                   'unknown'),
}
_DURATIONS = ('deadline', 'lifespan', 'liveliness_lease_duration')
_KEYS = ('history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
         'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions')


@dataclass(frozen=True)
class QosProfile:
    """One offered QoS profile.

    Durations are ``(sec, nsec)`` tuples; :data:`INFINITE` means no limit.
    """

    history: str = 'keep_last'
    depth: int = 10
    reliability: str = 'reliable'
    durability: str = 'volatile'
    deadline: tuple = INFINITE
    lifespan: tuple = INFINITE
    liveliness: str = 'automatic'
    liveliness_lease_duration: tuple = INFINITE
    avoid_ros_namespace_conventions: bool = False

    def __post_init__(self):
        for policy, allowed in POLICY_VALUES.items():
            if getattr(self, policy) not in allowed:
                raise ValueError(f'QoS {policy} must be one of {allowed}, '
                                 f'got {getattr(self, policy)!r}')
        if not isinstance(self.depth, int) or isinstance(self.depth, bool) or self.depth < 0:
            raise ValueError(f'QoS depth must be an integer >= 0, got {self.depth!r}')
        for name in _DURATIONS:
            value = getattr(self, name)
            if (len(value) != 2 or not all(isinstance(v, int) and v >= 0 for v in value)
                    or value[1] >= 1_000_000_000):
                raise ValueError(f'QoS {name} must be (sec, nsec) with 0 <= nsec < 1e9, '
                                 f'got {value!r}')
            object.__setattr__(self, name, tuple(value))
        if not isinstance(self.avoid_ros_namespace_conventions, bool):
            raise ValueError('QoS avoid_ros_namespace_conventions must be a bool')

    def to_dict(self):
        """Return the rosbag2 v9 mapping (key order as rosbag2 writes it)."""
        out = asdict(self)
        for name in _DURATIONS:
            sec, nsec = out[name]
            out[name] = {'sec': sec, 'nsec': nsec}
        return {key: out[key] for key in _KEYS}

    @classmethod
    def from_dict(cls, mapping):
        """Build a profile from a rosbag2 v9 mapping; every key is required."""
        if not isinstance(mapping, dict):
            raise ValueError(f'a QoS profile must be a mapping, got {type(mapping).__name__}')
        missing = [key for key in _KEYS if key not in mapping]
        if missing:
            raise ValueError(f'QoS profile lacks {missing}')
        values = dict(mapping)
        for name in _DURATIONS:
            duration = values[name]
            if not isinstance(duration, dict) or set(duration) != {'sec', 'nsec'}:
                raise ValueError(f'QoS {name} must be a mapping with sec and nsec')
            values[name] = (duration['sec'], duration['nsec'])
        return cls(**{key: values[key] for key in _KEYS})

    def replace(self, **changes):
        """Return a copy with some fields changed."""
        return QosProfile(**{**asdict(self), **changes})


#: Default publisher profile of rclcpp/rclpy (reliable, volatile, keep_last 10).
DEFAULT = QosProfile()
#: Latched state: reliable, transient_local, keep_last 1.
LATCHED = QosProfile(depth=1, durability='transient_local')
#: rclpy's sensor-data profile (best effort, keep_last 5).
SENSOR_DATA = QosProfile(depth=5, reliability='best_effort')


def profiles_to_list(profiles):
    """Return the metadata.yaml value: a list of rosbag2 v9 mappings."""
    return [profile.to_dict() for profile in profiles]


def profiles_to_yaml(profiles):
    """Return the channel-metadata string: the same list dumped as YAML text."""
    if not profiles:
        return ''
    return yaml.safe_dump(profiles_to_list(profiles), sort_keys=False,
                          default_flow_style=False)


def profiles_from_value(value):
    """Parse ``offered_qos_profiles`` from metadata.yaml (list) or channel metadata (str).

    Raises
    ------
    ValueError
        If the value is neither, or a profile is malformed.
    """
    if isinstance(value, str):
        value = yaml.safe_load(value) if value.strip() else []
    if value is None:
        return ()
    if not isinstance(value, list):
        raise ValueError(f'offered_qos_profiles must be a list, got {type(value).__name__}')
    return tuple(QosProfile.from_dict(item) for item in value)
