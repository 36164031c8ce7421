"""The controller's parameter store: validation, atomic persistence, history, audit log."""
import json
import math
import os

import numpy as np
import pytest

from rps_calib.handoff import parameter_store
from rps_calib.handoff.parameter_store import (ParameterRecord, ParameterStore, StoreError,
                                               validate_record, ValidationLimits)
from rps_calib.model.parameters import PARAM_NAMES, ParameterSet, TOLERANCES


class Clock:
    def __init__(self):
        self.now = 1_700_000_000 * 10 ** 9

    def __call__(self):
        self.now += 1000
        return self.now


def _record(set_id='cal-1', params=None, **kw):
    params = ParameterSet.random(np.random.default_rng(4)) if params is None else params
    return ParameterRecord(params, set_id, 'test', 123, **kw)


def test_a_new_store_holds_nominal_and_says_so(tmp_path):
    store = ParameterStore(tmp_path / 'state', clock=Clock())
    assert store.active.id == 'nominal' and store.ids == ('nominal',)
    assert store.active.params == ParameterSet.nominal()
    assert not store.restored
    assert [e['event'] for e in store.read_audit()] == ['init']
    assert json.loads((tmp_path / 'state' / 'parameters.json').read_text())['active_id'] == \
        'nominal'


def test_apply_persists_and_a_new_store_restores_bit_for_bit(tmp_path):
    store = ParameterStore(tmp_path, clock=Clock())
    record = _record(std_devs=np.full(21, 1e-3), rms_residual=0.12,
                     predicted_max_error=0.3, record_count=50, summary={'iterations': 7})
    store.apply(record, signed=True)
    again = ParameterStore(tmp_path, clock=Clock())
    assert again.restored and again.active.id == 'cal-1'
    assert np.array_equal(again.active.params.values, record.params.values)
    assert np.array_equal(again.active.std_devs, record.std_devs)
    assert (again.active.rms_residual, again.active.predicted_max_error,
            again.active.record_count, again.active.summary) == (0.12, 0.3, 50, {'iterations': 7})
    events = [e['event'] for e in again.read_audit()]
    assert events == ['init', 'apply', 'restore']
    assert again.read_audit()[1]['signed'] is True
    assert sorted(os.listdir(tmp_path)) == ['audit.jsonl', 'parameters.json']


def test_history_and_rollback(tmp_path):
    store = ParameterStore(tmp_path, clock=Clock())
    store.apply(_record('a'))
    store.apply(_record('b', ParameterSet.nominal().replace(d1x=0.5)))
    assert store.ids == ('nominal', 'a', 'b') and store.active.id == 'b'
    store.rollback('a')
    assert store.active.id == 'a' and store.ids == ('nominal', 'a', 'b')
    with pytest.raises(KeyError):
        store.rollback('zzz')
    with pytest.raises(ValueError, match='already in the history'):
        store.apply(_record('a'))
    assert ParameterStore(tmp_path, clock=Clock()).active.id == 'a'
    events = [e['event'] for e in store.read_audit()]
    assert events == ['init', 'apply', 'apply', 'rollback', 'restore']


def test_a_failed_write_changes_nothing(tmp_path, monkeypatch):
    store = ParameterStore(tmp_path, clock=Clock())
    before = (tmp_path / 'parameters.json').read_bytes()

    def broken(path, text):
        raise OSError(28, 'No space left on device')

    monkeypatch.setattr(parameter_store, 'atomic_write_text', broken)
    with pytest.raises(StoreError, match='No space left'):
        store.apply(_record())
    with pytest.raises(StoreError):
        store.rollback('nominal')
    assert store.active.id == 'nominal' and store.ids == ('nominal',)
    assert (tmp_path / 'parameters.json').read_bytes() == before


def test_atomic_write_replaces_whole_files(tmp_path):
    path = tmp_path / 'f.json'
    parameter_store.atomic_write_text(path, 'old\n')
    parameter_store.atomic_write_text(path, 'new\n')
    assert path.read_text() == 'new\n' and os.listdir(tmp_path) == ['f.json']


@pytest.mark.parametrize('text', ['{not json', '{"version": 99}', '{"version": 1}',
                                  '{"version": 1, "active_id": "x", "history": []}'])
def test_an_unreadable_state_file_is_not_silently_replaced(tmp_path, text):
    (tmp_path / 'parameters.json').write_text(text)
    with pytest.raises(StoreError, match='unreadable .* move it away'):
        ParameterStore(tmp_path)
    assert (tmp_path / 'parameters.json').read_text() == text


def test_nonces_persist_and_age_out(tmp_path):
    clock = Clock()
    store = ParameterStore(tmp_path, clock=clock)
    store.consume_nonce('n1', clock.now, window_ns=10 ** 9)
    assert 'n1' in ParameterStore(tmp_path, clock=clock).nonces
    clock.now += 2 * 10 ** 9
    store.consume_nonce('n2', clock.now, window_ns=10 ** 9)
    restored = ParameterStore(tmp_path, clock=clock).nonces
    assert 'n2' in restored and 'n1' not in restored


def test_audit_log_is_append_only_json_lines(tmp_path):
    store = ParameterStore(tmp_path, clock=Clock())
    store.audit('refuse', id='x', reason='unsigned')
    lines = (tmp_path / 'audit.jsonl').read_text().splitlines()
    assert len(lines) == 2 and json.loads(lines[1])['reason'] == 'unsigned'
    assert json.loads(lines[1])['time'].endswith('+00:00')
    ParameterStore(tmp_path, clock=Clock())
    assert (tmp_path / 'audit.jsonl').read_text().splitlines()[:2] == lines


# -- validation ------------------------------------------------------------------------------
def test_values_within_the_bands_pass():
    limits = ValidationLimits(tolerance_multiple=1.0)
    edge = ParameterSet(TOLERANCES * 0.999)
    assert validate_record(_record(params=edge), limits).ok


@pytest.mark.parametrize('name', PARAM_NAMES)
def test_each_value_beyond_k_bands_is_named_with_its_limit(name):
    i = PARAM_NAMES.index(name)
    values = np.zeros(21)
    values[i] = -TOLERANCES[i] * 3.01
    verdict = validate_record(_record(params=ParameterSet(values)), ValidationLimits(3.0))
    assert not verdict.ok and len(verdict.reasons) == 1
    unit = 'deg' if name.startswith('a') else 'mm'
    assert verdict.reasons[0].startswith(f'{name} = ')
    assert f'{unit} is outside ±' in verdict.reasons[0] and '3 x the tolerance band' in \
        verdict.message


def test_angles_are_reported_in_degrees():
    params = ParameterSet.nominal().replace(a2=1.0)
    verdict = validate_record(_record(params=params), ValidationLimits(5.0))
    assert verdict.message == 'a2 = 1 deg is outside ±0.25 deg (5 x the tolerance band)'


def test_residual_prediction_std_and_id_rules():
    limits = ValidationLimits(5.0, max_rms_residual=0.5, max_predicted_error=0.8)
    nominal = ParameterSet.nominal()
    cases = [
        (_record(params=nominal, rms_residual=0.6), 'rms_residual = 0.6 mm exceeds the limit'),
        (_record(params=nominal, predicted_max_error=0.9), 'predicted_max_error = 0.9 mm'),
        (_record(params=nominal, rms_residual=math.nan), 'rms_residual = nan mm is not'),
        (_record(params=nominal, predicted_max_error=-1.0), 'is not a finite number >= 0'),
        (_record(params=nominal, std_devs=np.r_[np.zeros(20), math.inf]),
         'std_dev of zf = inf'),
        (_record(params=nominal, std_devs=np.zeros(3)), 'std_devs: 3 values'),
        (_record('bad id!', nominal), "id 'bad id!' is not"),
        (_record('', nominal), "id '' is not"),
        (_record('x' * 129, nominal), 'is not 1-128 characters'),
    ]
    for record, reason in cases:
        verdict = validate_record(record, limits)
        assert not verdict.ok and reason in verdict.message, verdict.message
    assert 'already in the history' in validate_record(
        _record('nominal', nominal), limits, known_ids=('nominal',)).message


@pytest.mark.parametrize('field', ['tolerance_multiple', 'max_rms_residual',
                                   'max_predicted_error'])
@pytest.mark.parametrize('value', [0.0, -1.0, math.nan, math.inf])
def test_limits_must_be_positive_and_finite(field, value):
    with pytest.raises(ValueError, match=field):
        ValidationLimits(**{field: value})


def test_a_full_disk_leaves_no_temporary_file_and_names_the_file(tmp_path):
    from tiny_disk import tiny_disk
    with tiny_disk(tmp_path / 'disk', size=64 * 1024) as disk:
        path = disk.path / 'qualification.json'
        parameter_store.atomic_write_text(path, 'old\n')
        disk.fill()
        with pytest.raises(OSError, match='No space left') as info:
            parameter_store.atomic_write_text(path, 'x' * 100000)
        assert info.value.filename == str(path)
        assert sorted(os.listdir(disk.path)) == ['filler', 'qualification.json']
        assert path.read_text() == 'old\n'
        disk.free()
        parameter_store.atomic_write_text(path, 'new\n')
        assert path.read_text() == 'new\n' and os.listdir(disk.path) == ['qualification.json']


def test_the_state_store_refuses_a_full_disk_by_name_and_recovers(tmp_path):
    from tiny_disk import tiny_disk
    with tiny_disk(tmp_path / 'disk', size=128 * 1024) as disk:
        store = ParameterStore(disk.path, clock=Clock())
        disk.fill()
        with pytest.raises(StoreError, match='parameters.json: cannot write .No space left'):
            store.apply(_record())
        assert not [n for n in os.listdir(disk.path) if n.endswith('.tmp')]
        disk.free()
        store.apply(_record())
        assert store.active.id != 'nominal'
