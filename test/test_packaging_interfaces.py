"""rps_calib_msgs: the public interface names and types, SI unit comments, result codes."""
import pathlib
import re

import pytest
from rps_calib_msgs import action, msg, srv

ROOT = pathlib.Path(__file__).resolve().parents[1]
DEFS = ROOT / 'msg_defs'

S, D, U8, U32, I32, B = 'string', 'double', 'uint8', 'uint32', 'int32', 'boolean'
SD, SS, D2 = 'sequence<double>', 'sequence<string>', 'double[2]'
POINT, VEC = 'geometry_msgs/Point', 'geometry_msgs/Vector3'
PARAMS = 'rps_calib_msgs/KinematicParameters'

#: (interface type, part) -> {field: rosidl type}, as agreed with the node suite.
EXPECTED = {
    (msg.KinematicParameters, None): {
        'header': 'std_msgs/Header', 'id': S, 'source': S,
        'created': 'builtin_interfaces/Time', 'names': SS, 'values': SD, 'std_devs': SD,
        'rms_residual': D, 'predicted_max_error': D, 'record_count': U32,
        'summary_json': S, 'nonce': S, 'signature': S},
    (msg.Measurement, None): {
        'header': 'std_msgs/Header', 'campaign_id': S, 'index': U32, 'kind': U8,
        'plane_z': D, 'legs': 'double[3]', 'table_x': D, 'table_y': D,
        'commanded_tilt': D, 'commanded_azimuth': D, 'touch_resolution': D},
    (srv.ForwardKinematics, 'Request'): {'legs': SD},
    (srv.ForwardKinematics, 'Response'): {
        'success': B, 'message': S, 'parameter_set_id': S, 'focus': f'sequence<{POINT}>',
        'axis': f'sequence<{VEC}>', 'vertices': f'sequence<{POINT}>',
        'status': 'sequence<uint8>', 'row_messages': SS},
    (srv.InverseKinematics, 'Request'): {
        'focus_height': SD, 'axis': f'sequence<{VEC}>', 'target': f'sequence<{POINT}>'},
    (srv.InverseKinematics, 'Response'): {
        'success': B, 'message': S, 'parameter_set_id': S, 'legs': SD,
        'focus': f'sequence<{POINT}>', 'table_offset': SD, 'status': 'sequence<uint8>',
        'row_messages': SS},
    (srv.ApplyParameters, 'Request'): {'parameters': PARAMS},
    (srv.ApplyParameters, 'Response'): {'accepted': B, 'error_string': S, 'active_id': S},
    (srv.RollbackParameters, 'Request'): {'id': S, 'stamp': 'builtin_interfaces/Time',
                                          'nonce': S, 'signature': S},
    (srv.RollbackParameters, 'Response'): {'success': B, 'error_string': S, 'active_id': S},
    (srv.GetParameterHistory, 'Request'): {},
    (srv.GetParameterHistory, 'Response'): {
        'ids': SS, 'sources': SS, 'created': 'sequence<builtin_interfaces/Time>',
        'active_id': S},
    (srv.StartRecording, 'Request'): {'bag_name': S, 'topics': SS},
    (srv.StartRecording, 'Response'): {'success': B, 'message': S, 'path': S},
    (action.MoveActuators, 'Goal'): {'legs': SD, 'table': SD},
    (action.MoveActuators, 'Result'): {
        'error_code': I32, 'error_string': S, 'legs': SD, 'table': SD,
        'stamp': 'builtin_interfaces/Time'},
    (action.MoveActuators, 'Feedback'): {'legs': SD, 'table': SD},
    (action.MoveFocus, 'Goal'): {'target': POINT, 'axis': VEC},
    (action.MoveFocus, 'Result'): {
        'error_code': I32, 'error_string': S, 'legs': SD, 'table': SD,
        'parameter_set_id': S},
    (action.MoveFocus, 'Feedback'): {'progress': D},
    (action.CollectMeasurements, 'Goal'): {
        'campaign_id': S, 'resume': B, 'plane_z': SD, 'tilt': SD, 'azimuth': SD},
    (action.CollectMeasurements, 'Result'): {
        'error_code': I32, 'error_string': S, 'records': U32, 'campaign_id': S,
        'missing_poses': 'sequence<uint32>', 'touch_resolution': D,
        'failed_poses': 'sequence<uint32>', 'failure_reasons': SS},
    (action.Probe, 'Goal'): {'legs': SD, 'table': SD, 'feed_rate': D, 'edge': U8},
    (action.Probe, 'Result'): {
        'error_code': I32, 'error_string': S, 'latched_legs': SD, 'latched_table': SD,
        'trigger_stamp': 'builtin_interfaces/Time', 'servo_period': D,
        'encoder_resolution': D, 'legs': SD, 'table': SD},
    (action.Probe, 'Feedback'): {'legs': SD, 'table': SD, 'contact': B},
    (action.Align, 'Goal'): {'plane_z': D, 'pose_index': U32, 'pose_count': U32, 'mark': B},
    (action.Align, 'Result'): {'error_code': I32, 'error_string': S, 'table_x': D,
                               'table_y': D},
    (action.Align, 'Feedback'): {'status': S, 'table_x': D, 'table_y': D},
    (action.CollectMeasurements, 'Feedback'): {
        'pose_index': U32, 'pose_count': U32, 'status': S},
    (action.Calibrate, 'Goal'): {
        'bag_path': S, 'campaign_id': S, 'robust': B, 'parameter_subset': SS,
        'max_iterations': U32, 'apply': B},
    (action.Calibrate, 'Result'): {
        'error_code': I32, 'error_string': S, 'parameters': PARAMS, 'iterations': U32,
        'rms_residual': D, 'max_residual': D, 'condition_number': D,
        'unidentifiable': SS, 'rejected_records': SS,
        'planes': SD, 'predicted_p50': SD, 'predicted_p95': SD, 'report_json': S},
    (action.Calibrate, 'Feedback'): {'iteration': U32, 'cost': D, 'rms_residual': D},
    (action.AutoCalibrate, 'Goal'): {
        'target': D, 'confidence': D, 'planes': SD, 'pose_budget': U32, 'batch_size': U32,
        'apply': B},
    (action.AutoCalibrate, 'Result'): {
        'error_code': I32, 'error_string': S, 'proven': B, 'campaign_id': S, 'poses': U32,
        'records': U32, 'parameters': PARAMS, 'planes': SD, 'predicted_p50': SD,
        'predicted_p95': SD, 'predicted_bound': SD, 'rms_residual': D, 'report_json': S},
    (action.AutoCalibrate, 'Feedback'): {
        'batch': U32, 'poses': U32, 'planes': SD, 'predicted_p50': SD, 'predicted_p95': SD,
        'predicted_bound': SD, 'rms_residual': D, 'proven': B},
    (action.Qualify, 'Goal'): {'plane_z': D, 'tilt': D, 'azimuth': D, 'repeats': U32,
                               'confidence': D},
    (action.Qualify, 'Result'): {
        'error_code': I32, 'error_string': S, 'qualification_id': S, 'repeats': U32,
        'alignment_noise': D, 'alignment_ci': D2, 'probe_repeatability': D, 'probe_ci': D2,
        'reversal': D2, 'reversal_ci_x': D2, 'reversal_ci_y': D2, 'z_weight': D,
        'qualification_json': S},
    (action.Qualify, 'Feedback'): {'repeat': U32, 'repeats': U32, 'status': S},
    (action.AcceptanceTest, 'Goal'): {'plane_z': SD, 'cycles': U32, 'quick': B, 'limit': D},
    (action.AcceptanceTest, 'Result'): {
        'error_code': I32, 'error_string': S, 'verdict': S, 'summary': S,
        'parameter_set_id': S, 'qualification_id': S, 'cycles': U32, 'has_truth': B,
        'plane_z': SD, 'tilt': SD, 'azimuth': SD, 'ap': SD, 'u_ap': SD, 'rp': SD,
        'rp_noise': SD, 'true_ap': SD, 'true_rp': SD, 'pose_verdicts': SS, 'report_json': S},
    (action.AcceptanceTest, 'Feedback'): {'cycle': U32, 'cycle_count': U32, 'status': S},
}

#: Result codes each action defines (success 1, errors negative, INTERNAL_ERROR 0: the
#: message default never reads as success).
RESULT_CODES = {
    action.MoveActuators: ('SUCCESSFUL', 'INVALID_GOAL', 'OUT_OF_RANGE', 'CANCELED'),
    action.MoveFocus: ('SUCCESSFUL', 'INVALID_GOAL', 'OUT_OF_RANGE', 'CANCELED'),
    action.CollectMeasurements: ('SUCCESSFUL', 'INVALID_GOAL', 'CANCELED'),
    action.Probe: ('TRIGGERED', 'NO_CONTACT', 'ALREADY_TRIGGERED', 'OUT_OF_RANGE', 'CANCELED',
                   'INVALID_GOAL', 'ABORTED'),
    action.Align: ('CONFIRMED', 'REFUSED', 'CANCELED', 'INVALID_GOAL'),
    action.Calibrate: ('SUCCESS', 'INVALID_GOAL', 'NO_DATA', 'NOT_IDENTIFIABLE', 'CANCELED',
                       'APPLY_REFUSED', 'FAILED'),
    action.AutoCalibrate: ('SUCCESS', 'INVALID_GOAL', 'NOT_PROVEN', 'CANCELED', 'COLLECT_FAILED',
                           'APPLY_REFUSED', 'FAILED'),
    action.Qualify: ('SUCCESSFUL', 'INVALID_GOAL', 'FAILED', 'CANCELED'),
    action.AcceptanceTest: ('SUCCESSFUL', 'INVALID_GOAL', 'NOT_QUALIFIED', 'FAILED', 'CANCELED'),
}


def _id(key):
    kind, part = key
    return kind.__name__ + ('.' + part if part else '')


@pytest.mark.parametrize('key', EXPECTED, ids=_id)
def test_fields(key):
    kind, part = key
    cls = getattr(kind, part) if part else kind
    assert cls.get_fields_and_field_types() == EXPECTED[key]


def test_every_interface_file_is_checked():
    files = {p.stem for p in DEFS.glob('*/*') if p.suffix in ('.msg', '.srv', '.action')}
    assert files == {kind.__name__ for kind, _ in EXPECTED}


@pytest.mark.parametrize('kind', RESULT_CODES, ids=lambda k: k.__name__)
def test_result_codes(kind):
    values = {name: getattr(kind.Result, name) for name in RESULT_CODES[kind]}
    success = next(n for n in ('SUCCESS', 'SUCCESSFUL', 'TRIGGERED', 'CONFIRMED')
                   if n in values)
    assert values[success] == 1 and kind.Result.INTERNAL_ERROR == 0
    assert kind.Result().error_code == kind.Result.INTERNAL_ERROR
    assert len(set(values.values())) == len(values), 'result codes must differ'
    assert all(v < 0 for name, v in values.items() if name != success)


def test_status_and_kind_constants():
    for kind in (srv.ForwardKinematics, srv.InverseKinematics):
        assert kind.Response.STATUS_OK == 0
        assert kind.Response.STATUS_OUT_OF_RANGE != 0
    assert (msg.Measurement.KIND_HOME, msg.Measurement.KIND_POSE) == (0, 1)


FIELD = re.compile(r'^(?P<type>[\w/]+)(?P<array>\[\d*\])?\s+(?P<name>\w+)\s*(?P<rest>.*)$')


@pytest.mark.parametrize('path', sorted(DEFS.glob('*/*.*')), ids=lambda p: p.name)
def test_float_fields_state_their_unit(path):
    """Every float field carries a unit comment: ``# [m]``, ``# [rad]``, ``# [1]``, ..."""
    missing = []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        match = FIELD.match(line.strip())
        if not match or match['type'] not in ('float32', 'float64'):
            continue
        if '=' in match['rest'].split('#')[0]:
            continue  # a constant
        comment = match['rest'].partition('#')[2]
        if not re.search(r'\[[^\]]+\]', comment):
            missing.append(f'{path.name}:{number}: {line.strip()}')
    assert not missing, 'float fields without a [unit] comment:\n' + '\n'.join(missing)
