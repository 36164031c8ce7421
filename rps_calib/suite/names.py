"""Interface names of the node suite, relative to the suite's ROS namespace (no ROS import).

Every topic, service and action of the nodes is a *relative* name: rcl resolves it
against the node's namespace, so the default namespace ``/`` gives the names the suite
always had (``/rps/measurements``, ``/joint_states``) and ``--ros-args -r __ns:=/hifu2``
(``rps-calib up --namespace hifu2``) moves a whole machine's suite to ``/hifu2/rps/...``,
``/hifu2/joint_states``. Nodes, the CLI, the demo and the tests take the names from here.

Per-machine state follows the namespace too (:func:`state_root`): the default namespace
keeps ``$XDG_STATE_HOME/rps_calib``; ``/hifu2`` uses
``$XDG_STATE_HOME/rps_calib/namespaces/hifu2``, so two machines never share a controller
state directory, a hand-off key or a bag directory unless told to.
"""
import os
from pathlib import Path
import re

from rps_calib.handoff.signing import KEY_ENV
from rps_calib.handoff.state import state_dir

# -- driver (the machine) ------------------------------------------------------------------
#: sensor_msgs/JointState: leg inputs and table axes [m].
JOINT_STATES = 'joint_states'
#: std_msgs/Bool: the probe touches a mounted plane.
PROBE_CONTACT = 'rps/probe/contact'
#: geometry_msgs/PointStamped: the simulated machine's true focus (simulation only).
TRUE_FOCUS = 'rps/driver/true_focus'
#: action rps_calib_msgs/MoveActuators.
DRIVER_MOVE = 'rps/driver/move'
#: action rps_calib_msgs/Probe: probing moves latched at the trigger.
DRIVER_PROBE = 'rps/driver/probe'
#: std_msgs/String, latched (JSON): goals served and simulated motion time (simulation).
DRIVER_STATISTICS = 'rps/driver/statistics'

# -- operator --------------------------------------------------------------------------------
#: action rps_calib_msgs/Align: the operator aligns the table (operator_sim or the console).
OPERATOR_ALIGN = 'rps/operator/align'

# -- controller ----------------------------------------------------------------------------
#: rps_calib_msgs/KinematicParameters, latched: the active parameter set.
KINEMATIC_PARAMETERS = 'rps/kinematic_parameters'
#: rps_calib_msgs/Measurement: the records of the campaigns.
MEASUREMENTS = 'rps/measurements'
#: action rps_calib_msgs/MoveFocus.
MOVE_FOCUS = 'rps/move_focus'
#: action rps_calib_msgs/CollectMeasurements.
COLLECT_MEASUREMENTS = 'rps/collect_measurements'
#: The status topic of :data:`COLLECT_MEASUREMENTS` (the recorder's campaign mode).
COLLECT_MEASUREMENTS_STATUS = COLLECT_MEASUREMENTS + '/_action/status'
#: action rps_calib_msgs/Qualify: qualify the measuring chain.
QUALIFY = 'rps/qualify'
#: std_msgs/String, latched (JSON, mm): the controller's current qualification.
QUALIFICATION = 'rps/qualification'
#: action rps_calib_msgs/AcceptanceTest: ISO 9283-style acceptance test of the active set.
ACCEPTANCE_TEST = 'rps/acceptance_test'
#: service rps_calib_msgs/ApplyParameters (the hand-off).
APPLY_PARAMETERS = 'rps/controller/apply_parameters'
#: service rps_calib_msgs/RollbackParameters.
ROLLBACK = 'rps/controller/rollback'
#: service rps_calib_msgs/GetParameterHistory.
HISTORY = 'rps/controller/history'

# -- kinematics, calibration, recorder -----------------------------------------------------
#: service rps_calib_msgs/ForwardKinematics.
FORWARD_KINEMATICS = 'rps/forward_kinematics'
#: service rps_calib_msgs/InverseKinematics.
INVERSE_KINEMATICS = 'rps/inverse_kinematics'
#: action rps_calib_msgs/Calibrate.
CALIBRATE = 'rps/calibrate'
#: The calibration node's measure-until-proven action (AutoCalibrate).
AUTO_CALIBRATE = 'rps/auto_calibrate'
#: service rps_calib_msgs/StartRecording.
RECORDER_START = 'rps/recorder/start'
#: service std_srvs/Trigger.
RECORDER_STOP = 'rps/recorder/stop'

#: The default namespace: the names above resolve to ``/<name>``.
DEFAULT_NAMESPACE = '/'
_TOKEN = re.compile(r'[A-Za-z_][A-Za-z0-9_]*\Z')


def normalize_namespace(namespace, field='namespace'):
    """The absolute form of a namespace: ``'hifu2'`` and ``'/hifu2'`` give ``'/hifu2'``.

    ``''`` and ``'/'`` give :data:`DEFAULT_NAMESPACE`. Tokens follow the ROS 2 name rules
    (letters, digits and underscores, not starting with a digit; ``/`` between tokens;
    ``~`` and substitutions are not allowed).

    Raises
    ------
    ValueError
        Naming ``field`` and the offending token.
    """
    text = str(namespace).strip()
    if text in ('', '/'):
        return DEFAULT_NAMESPACE
    tokens = text[1:].split('/') if text.startswith('/') else text.split('/')
    for token in tokens:
        if not _TOKEN.match(token):
            raise ValueError(f'{field}: {namespace!r} is not a ROS namespace: token '
                             f'{token!r} must be letters, digits and underscores, not '
                             'starting with a digit, one "/" between tokens')
    return '/' + '/'.join(tokens)


def resolve(name, namespace=DEFAULT_NAMESPACE):
    """The absolute name of relative interface ``name`` in ``namespace``.

    >>> resolve(MEASUREMENTS), resolve(JOINT_STATES, 'hifu2')
    ('/rps/measurements', '/hifu2/joint_states')
    """
    namespace = normalize_namespace(namespace)
    return f'{namespace.rstrip("/")}/{name}'


def state_root(namespace=DEFAULT_NAMESPACE, env=None):
    """Directory of one machine's state: controller state, hand-off key, bags, logs.

    ``$XDG_STATE_HOME/rps_calib`` (default ``~/.local/state/rps_calib``) for the default
    namespace, ``.../rps_calib/namespaces/<ns>`` otherwise (``<ns>`` without the leading
    ``/``; a nested namespace gives nested directories).
    """
    return Path(state_dir(normalize_namespace(namespace), env))


def default_state_dir(namespace=DEFAULT_NAMESPACE, env=None):
    """The controller's default state directory: ``state_root(namespace)/controller``."""
    return state_root(namespace, env) / 'controller'


def default_key_file(namespace=DEFAULT_NAMESPACE, env=None):
    """The default hand-off key: ``$RPS_CALIB_HANDOFF_KEY`` if set (it names one key for
    every machine), else ``state_root(namespace)/handoff.key``."""
    env = os.environ if env is None else env
    return Path(env[KEY_ENV]) if env.get(KEY_ENV) else state_root(namespace, env) / 'handoff.key'
