"""Hand-off signing: HMAC-SHA256 over the set and metadata, nonce and stamp, 0600 key file."""
import dataclasses
import math
import os
import stat
import threading

import pytest

from rps_calib import handoff
from rps_calib.handoff import KeyFileError, NonceLedger, SignedFields
from rps_calib.handoff.parameter_store import ParameterRecord, validate_record

KEY = bytes(range(32))
NOW = 1_700_000_000 * 10 ** 9


def _fields(**changes):
    base = SignedFields(id='cal-7', source='calibration run 7', created_ns=NOW - 10 ** 9,
                        stamp_ns=NOW, names=('d1x', 'a1'), values=(0.0012, 5.0e-4),
                        std_devs=(1e-5, 2e-6), rms_residual=1.5e-4, predicted_max_error=3e-4,
                        record_count=50, summary_json='{"iterations": 9}', nonce='abc123')
    return dataclasses.replace(base, **changes)


def test_a_signed_set_verifies():
    fields = _fields()
    signature = handoff.sign(fields, KEY)
    assert len(signature) == 64
    verdict = handoff.verify(fields, signature, KEY, seen_nonces=set(), max_age=60.0, now=NOW)
    assert verdict.ok and verdict.code == 'ok'
    assert handoff.verify(fields, signature.upper(), KEY).ok


@pytest.mark.parametrize('change', [
    {'id': 'cal-8'}, {'source': 'elsewhere'}, {'created_ns': NOW}, {'stamp_ns': NOW + 1},
    {'names': ('a1', 'd1x')}, {'values': (0.0012000000000000001, 5.0e-4)},
    {'values': (0.0012,)}, {'std_devs': ()}, {'rms_residual': 1.6e-4},
    {'predicted_max_error': 0.0}, {'record_count': 51}, {'summary_json': '{}'},
    {'nonce': 'abc124'}, {'values': (-0.0, 5.0e-4)},
])
def test_any_change_of_content_or_metadata_breaks_the_signature(change):
    signature = handoff.sign(_fields(), KEY)
    verdict = handoff.verify(_fields(**change), signature, KEY)
    assert not verdict.ok and verdict.code == 'bad_signature'


def test_nan_is_signed_exactly_and_left_to_validation():
    fields = _fields(values=(math.nan, 5.0e-4))
    assert handoff.verify(fields, handoff.sign(fields, KEY), KEY).ok
    assert handoff.canonical_bytes(fields) != handoff.canonical_bytes(_fields())


@pytest.mark.parametrize('signature, code', [
    ('', 'unsigned'), ('zz' * 32, 'malformed_signature'), ('ab' * 31, 'malformed_signature'),
])
def test_unsigned_and_malformed_signatures(signature, code):
    verdict = handoff.verify(_fields(), signature, KEY)
    assert (verdict.ok, verdict.code) == (False, code)
    assert verdict.message


def test_wrong_key_is_a_bad_signature():
    signature = handoff.sign(_fields(), bytes(32))
    assert handoff.verify(_fields(), signature, KEY).code == 'bad_signature'


def test_nonce_required_and_single_use():
    empty = _fields(nonce='')
    assert handoff.verify(empty, handoff.sign(empty, KEY), KEY).code == 'no_nonce'
    fields = _fields()
    signature = handoff.sign(fields, KEY)
    ledger = NonceLedger()
    assert handoff.verify(fields, signature, KEY, seen_nonces=ledger).ok
    ledger.add(fields.nonce, fields.stamp_ns)
    verdict = handoff.verify(fields, signature, KEY, seen_nonces=ledger)
    assert verdict.code == 'replayed' and 'abc123' in verdict.message


def test_stamp_window():
    fields = _fields()
    signature = handoff.sign(fields, KEY)
    assert handoff.verify(fields, signature, KEY, max_age=60.0, now=NOW + 59 * 10 ** 9).ok
    stale = handoff.verify(fields, signature, KEY, max_age=60.0, now=NOW + 61 * 10 ** 9)
    assert stale.code == 'stale' and '61.0 s old' in stale.message
    future = handoff.verify(fields, signature, KEY, max_age=60.0, now=NOW - 10 * 10 ** 9)
    assert future.code == 'future'
    assert handoff.verify(fields, signature, KEY, max_age=60.0, now=NOW - 4 * 10 ** 9).ok


def test_nonces_are_random_and_ledger_forgets_only_old_ones():
    assert len({handoff.new_nonce() for _ in range(100)}) == 100
    ledger = NonceLedger({'a': 1, 'b': 5})
    ledger.add('c', 9)
    assert ledger.prune(5) == 1
    assert 'a' not in ledger and 'b' in ledger and 'c' in ledger and len(ledger) == 2
    assert NonceLedger(ledger.to_dict()).to_dict() == {'b': 5, 'c': 9}


# -- key file --------------------------------------------------------------------------------
def test_ensure_key_creates_an_owner_only_key_once(tmp_path):
    old = os.umask(0)
    try:
        path = handoff.ensure_key(tmp_path / 'deep' / 'dir' / 'handoff.key')
    finally:
        os.umask(old)
    assert path == str(tmp_path / 'deep' / 'dir' / 'handoff.key')
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert stat.S_IMODE(os.stat(tmp_path / 'deep' / 'dir').st_mode) & 0o077 == 0
    key = handoff.load_key(path)
    assert len(key) == handoff.KEY_BYTES
    assert handoff.ensure_key(path) == path and handoff.load_key(path) == key
    assert sorted(os.listdir(tmp_path / 'deep' / 'dir')) == ['handoff.key']


def test_concurrent_creators_agree_on_one_key(tmp_path):
    path = tmp_path / 'handoff.key'
    keys, errors = [], []

    def create():
        try:
            keys.append(handoff.load_key(handoff.ensure_key(path)))
        except Exception as exc:  # noqa: BLE001 -- collected and asserted below
            errors.append(exc)

    threads = [threading.Thread(target=create) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and len(set(keys)) == 1
    assert os.listdir(tmp_path) == ['handoff.key']


@pytest.mark.parametrize('mode', [0o644, 0o640, 0o604, 0o660])
def test_a_key_readable_by_others_is_refused(tmp_path, mode):
    path = tmp_path / 'handoff.key'
    path.write_text(os.urandom(32).hex())
    path.chmod(mode)
    with pytest.raises(KeyFileError, match=rf'mode {mode:04o} .* \(chmod 600 '):
        handoff.load_key(path)
    with pytest.raises(KeyFileError):
        handoff.ensure_key(path)


@pytest.mark.parametrize('content, match', [
    ('not hex', 'not hexadecimal'), ('ab' * 16, 'key has 16 bytes'),
])
def test_malformed_keys_are_refused(tmp_path, content, match):
    path = tmp_path / 'handoff.key'
    path.write_text(content)
    path.chmod(0o600)
    with pytest.raises(KeyFileError, match=match):
        handoff.load_key(path)


def test_missing_key_and_symlinks_are_refused(tmp_path):
    with pytest.raises(KeyFileError, match='does not exist'):
        handoff.load_key(tmp_path / 'none.key')
    real = handoff.ensure_key(tmp_path / 'real.key')
    link = tmp_path / 'link.key'
    link.symlink_to(real)
    with pytest.raises(KeyFileError, match='cannot open'):
        handoff.load_key(link)
    (tmp_path / 'dir.key').mkdir(mode=0o700)
    with pytest.raises(KeyFileError):
        handoff.load_key(tmp_path / 'dir.key')


def test_short_keys_cannot_sign():
    with pytest.raises(KeyFileError, match='at least 32 bytes'):
        handoff.sign(_fields(), b'short')


def test_default_key_path_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv(handoff.KEY_ENV, str(tmp_path / 'k'))
    assert handoff.default_key_path() == str(tmp_path / 'k')
    monkeypatch.delenv(handoff.KEY_ENV)
    monkeypatch.setenv('XDG_STATE_HOME', str(tmp_path))
    assert handoff.default_key_path() == str(tmp_path / 'rps_calib' / 'handoff.key')


@pytest.mark.parametrize('set_id', ['cal-1\n', 'cal-1\r', '', 'x' * 129, 'a/b'])
def test_an_id_with_a_trailing_newline_or_a_slash_is_invalid(set_id):
    record = dataclasses.replace(ParameterRecord.nominal(), id=set_id)
    validation = validate_record(record)
    assert not validation.ok and 'id' in validation.message
