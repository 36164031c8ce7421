"""Who may change the active set: the controller's signature, rollback signatures, audit bounds.

Without DDS: :class:`rps_calib.handoff.ActiveSetGate`, the rollback signature and the
audit log's clipping and rotation.
"""
import dataclasses

import pytest

from rps_calib import handoff
from rps_calib.handoff import parameter_store
from rps_calib.handoff.parameter_store import ParameterStore
from rps_calib.handoff.signing import ACTIVE_SET, HANDOFF, SignedFields

KEY = bytes(range(32))
OTHER = bytes(range(1, 33))
NOW = 1_700_000_000 * 10 ** 9


def _fields(**changes):
    base = SignedFields(id='cal-7', source='controller', created_ns=NOW, stamp_ns=NOW,
                        names=('d1x',), values=(0.001,), nonce='n1', purpose=ACTIVE_SET)
    return dataclasses.replace(base, **changes)


def test_the_gate_adopts_only_the_controllers_later_sets():
    gate = handoff.ActiveSetGate(KEY)
    good = _fields()
    assert gate.check(good, handoff.sign(good, KEY)).ok
    gate.adopted(good)
    assert gate.check(good, '').code == 'unsigned'
    later = _fields(id='cal-8', stamp_ns=NOW + 1)
    assert gate.check(later, handoff.sign(later, OTHER)).code == 'bad_signature'
    captured_handoff = dataclasses.replace(later, purpose=HANDOFF)
    assert gate.check(later, handoff.sign(captured_handoff, KEY)).code == 'bad_signature'
    assert gate.check(good, handoff.sign(good, KEY)).code == 'replayed'     # not later
    assert gate.check(later, handoff.sign(later, KEY)).ok


def test_a_rollback_signature_binds_the_id_stamp_and_nonce():
    fields = handoff.rollback_fields('cal-1', NOW, 'n2')
    signature = handoff.sign(fields, KEY)
    assert handoff.verify(fields, signature, KEY, seen_nonces=set(), max_age=60, now=NOW).ok
    for other in (handoff.rollback_fields('cal-2', NOW, 'n2'),
                  handoff.rollback_fields('cal-1', NOW + 1, 'n2'),
                  handoff.rollback_fields('cal-1', NOW, 'n3')):
        assert handoff.verify(other, signature, KEY).code == 'bad_signature'
    assert handoff.verify(fields, signature, KEY, seen_nonces={'n2'}).code == 'replayed'
    with pytest.raises(ValueError, match='purpose'):
        handoff.sign(dataclasses.replace(fields, purpose='anything'), KEY)


def test_a_huge_id_makes_a_short_audit_line(tmp_path):
    store = ParameterStore(tmp_path)
    before = (tmp_path / 'audit.jsonl').stat().st_size
    store.audit('refuse', id='x' * 1_000_000 + '\n{"event": "apply"}', source='\x1b[2J' * 9)
    grown = (tmp_path / 'audit.jsonl').stat().st_size - before
    assert grown < 1000
    entry = store.read_audit()[-1]
    assert entry['id'].endswith('characters)') and '\n' not in entry['id']
    assert '\x1b' not in entry['source']


def test_the_audit_log_is_rotated_at_its_size_bound(tmp_path, monkeypatch):
    monkeypatch.setattr(parameter_store, 'AUDIT_MAX_BYTES', 2000)
    store = ParameterStore(tmp_path)
    for i in range(400):
        store.audit('refuse', id=f'attempt-{i}', reason='r' * 150)
    files = sorted(p.name for p in tmp_path.glob('audit.jsonl*'))
    assert files == ['audit.jsonl'] + [f'audit.jsonl.{k}'
                                       for k in range(1, parameter_store.AUDIT_KEEP + 1)]
    total = sum(p.stat().st_size for p in tmp_path.glob('audit.jsonl*'))
    assert total <= (parameter_store.AUDIT_KEEP + 1) * (2000 + 400)
    assert store.read_audit()[-1]['id'] == 'attempt-399'
