"""Launch the rps_calib node suite with ``ros2 launch`` (on installs that have it).

    ros2 launch rps_calib rps_calib.launch.py [machine_file:=M.yaml] [time_scale:=K]
        [state_dir:=DIR] [key_file:=PATH] [bag_dir:=DIR]

The same six nodes as ``rps-calib up`` (driver, operator_sim, kinematics, controller,
calibration, recorder), each its own process. The controller and the calibration server share the
hand-off key ``key_file`` (created with mode 0600 if missing). Set
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (``source env.sh``) to keep DDS on this
machine; ``ros2 launch`` passes the environment through.
"""
import os

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from rps_calib import handoff

PACKAGE = 'rps_calib'
#: Default state directory ($XDG_STATE_HOME/rps_calib).
STATE_DIR = os.path.join(os.environ.get('XDG_STATE_HOME') or os.path.join(
    os.path.expanduser('~'), '.local', 'state'), 'rps_calib')

ARGUMENTS = (
    ('machine_file', '', "driver's simulated machine file (YAML); '' = the driver's default"),
    ('time_scale', '1.0', "driver's speed-up of simulated actuator time (> 0)"),
    ('state_dir', os.path.join(STATE_DIR, 'controller'),
     "controller's persistent parameter sets, history and audit log"),
    ('key_file', handoff.default_key_path(), 'hand-off key (mode 0600), created if missing'),
    ('bag_dir', os.path.join(STATE_DIR, 'bags'), 'where the recorder writes bags'),
)


def _ensure_key(context):
    handoff.ensure_key(LaunchConfiguration('key_file').perform(context))
    return []


def _param(name, value_type=str):
    return ParameterValue(LaunchConfiguration(name), value_type=value_type)


def generate_launch_description():
    """The launch arguments, the key check and the six node processes."""
    def node(executable, **params):
        return Node(package=PACKAGE, executable=executable, name=executable, output='screen',
                    emulate_tty=True, parameters=[params] if params else [])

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
