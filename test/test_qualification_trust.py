"""Which qualification on ``/rps/qualification`` the calibration server weighs with.

A qualification sets the z weight of every later fit, so a foreign node must not be able
to change it: with the hand-off key the server adopts only a document the controller
signed (:func:`rps_calib.handoff.sign_document`, purpose ``qualification``) with a signing
stamp later than the one adopted before, like the active set's gate. Without a key it
adopts what it reads and says so. Checked on the server's callback, without DDS.
"""
import json
import types

import numpy as np
from std_msgs.msg import String

from rps_calib import handoff
from rps_calib.calibration.campaign.noise import NoiseModel
from rps_calib.calibration.quality.qualification import qualify, simulate_qualification
from rps_calib.model.parameters import ParameterSet
from rps_calib.nodes.calibration_server import CalibrationServer

KEY = bytes(range(32))
TRUTH = ParameterSet.random(np.random.default_rng(5))


def _document(noise):
    data = simulate_qualification(TRUTH, repeats=8, noise=NoiseModel('gauss', noise),
                                  rng=np.random.default_rng(3))
    return {'qualification': qualify(data).to_dict(), 'records': {}}


GENUINE, FORGED = _document(0.05), _document(0.4)


class _Logger:
    def __init__(self):
        self.lines = []

    def __getattr__(self, level):
        return lambda text, **kw: self.lines.append((level, text))


def _server(tmp_path, key=KEY):
    path = tmp_path / 'handoff.key'
    if key is not None:
        path.write_text(key.hex())
        path.chmod(0o600)
    logger = _Logger()
    return types.SimpleNamespace(key=None, key_path=str(path), qualification=None,
                                 qualification_gate=None, get_logger=lambda: logger,
                                 log=logger.lines)


def _publish(server, document):
    CalibrationServer.qualification_callback(server, String(data=json.dumps(document)))


def test_only_the_controllers_signed_qualification_is_adopted(tmp_path):
    server = _server(tmp_path)
    _publish(server, handoff.sign_document(GENUINE, KEY))
    assert server.qualification.id == GENUINE['qualification']['id']
    # a foreign node: unsigned, another key, a genuine signature over edited content
    forged_signature = dict(FORGED, signature=handoff.sign_document(GENUINE, KEY)['signature'])
    for forged in (FORGED, handoff.sign_document(FORGED, bytes(32)), forged_signature,
                   dict(FORGED, signature='x')):
        _publish(server, forged)
        assert server.qualification.id == GENUINE['qualification']['id']
    assert sum('ignored' in text for _, text in server.log) == 4


def test_an_older_publication_replayed_is_ignored(tmp_path):
    server = _server(tmp_path)
    old = handoff.sign_document(FORGED, KEY, stamp_ns=handoff.now_ns() - 10**9)
    _publish(server, handoff.sign_document(GENUINE, KEY))
    _publish(server, old)
    assert server.qualification.id == GENUINE['qualification']['id']
    assert any('replayed' in text for _, text in server.log)


def test_without_a_key_the_server_adopts_unverified_and_says_so(tmp_path):
    server = _server(tmp_path, key=None)
    _publish(server, FORGED)
    assert server.qualification.id == FORGED['qualification']['id']
    assert any('UNVERIFIED' in text for _, text in server.log)
