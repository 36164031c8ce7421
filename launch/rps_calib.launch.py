"""Launch the rps_calib node suite with ``ros2 launch`` (on installs that have it).

    ros2 launch rps_calib rps_calib.launch.py [machine_file:=M.yaml] [time_scale:=K]
        [namespace:=NS] [state_dir:=DIR] [key_file:=PATH] [bag_dir:=DIR]

The same six nodes as ``rps-calib up`` (driver, operator_sim, kinematics, controller,
calibration, recorder), each its own process. The controller and the calibration server share the
hand-off key ``key_file`` (created with mode 0600 if missing). ``namespace`` puts the
whole suite (one machine) under ``/NS/...``; the state directory, key and bags then
default to ``$XDG_STATE_HOME/rps_calib/namespaces/NS/`` (:mod:`rps_calib.suite.names`). Set
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (``source env.sh``) to keep DDS on this
machine; ``ros2 launch`` passes the environment through.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from rps_calib import handoff
from rps_calib.suite import names

PACKAGE = 'rps_calib'

ARGUMENTS = (
    ('machine_file', '', "driver's simulated machine file (YAML); '' = the driver's default"),
    ('time_scale', '1.0', "driver's speed-up of simulated actuator time (> 0)"),
    ('namespace', '', "ROS namespace of every node (one per machine); '' = /"),
    ('state_dir', '', "controller's persistent parameter sets, history and audit log; '' = "
     'STATE/controller, STATE = $XDG_STATE_HOME/rps_calib[/namespaces/NS]'),
    ('key_file', '', "hand-off key (mode 0600), created if missing; '' = "
     '$RPS_CALIB_HANDOFF_KEY or STATE/handoff.key'),
    ('bag_dir', '', "where the recorder writes bags; '' = STATE/bags"),
)


def _ensure_key(context):
    namespace = LaunchConfiguration('namespace').perform(context)
    key_file = LaunchConfiguration('key_file').perform(context)
    handoff.ensure_key(key_file or names.default_key_file(namespace))
    return []


def _param(name, value_type=str):
    return ParameterValue(LaunchConfiguration(name), value_type=value_type)


def generate_launch_description():
    """The launch arguments, the key check and the six node processes."""
    def node(executable, **params):
        return Node(package=PACKAGE, executable=executable, name=executable, output='screen',
                    namespace=LaunchConfiguration('namespace'), emulate_tty=True,
                    parameters=[params] if params else [])

    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=default, description=text)
          for name, default, text in ARGUMENTS),
        OpaqueFunction(function=_ensure_key),
        node('driver', machine_file=_param('machine_file'),
             time_scale=_param('time_scale', float)),
        node('operator_sim', machine_file=_param('machine_file')),
        node('kinematics', key_file=_param('key_file')),
        node('controller', state_dir=_param('state_dir'), key_file=_param('key_file')),
        node('calibration', key_file=_param('key_file')),
        node('recorder', output_dir=_param('bag_dir')),
    ])
