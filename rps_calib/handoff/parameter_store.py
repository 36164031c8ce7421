"""The controller's persistent parameter sets: active set, history, rollback, audit log.

A :class:`ParameterRecord` is one kinematic parameter set with its provenance and
calibration summary. A :class:`ParameterStore` keeps, in one state directory:

* ``parameters.json`` -- the history of every set the controller has held (oldest
  first), the id of the active one and the hand-off nonces seen recently. It is
  replaced atomically on every change: written to a temporary file in the same
  directory, fsynced, renamed over the old file, and the directory fsynced, so that a
  crash leaves either the old or the new state, never a torn file.
* ``audit.jsonl`` -- an append-only log, one JSON object per line, of every change and
  every refused attempt (time, event, id, source, reason), texts clipped to a few hundred
  characters, rotated at :data:`AUDIT_MAX_BYTES` (:meth:`ParameterStore.audit`).

:func:`validate_record` holds the acceptance rules for a new set (bounds relative to
docs/model.md's tolerance bands, calibration residual and predicted accuracy limits).

Units: values in the parameter vector units (mm; rad for a1-a3); the residual and the
predicted error in mm; times in ns since the epoch.
"""
import dataclasses
import datetime
import json
import math
import os
import re
import time

import numpy as np

from rps_calib.handoff import NonceLedger
from rps_calib.handoff.state import state_dir
from rps_calib.model.bounds import clip_text
from rps_calib.model.parameters import ANGLE_PARAMS, PARAM_NAMES, TOLERANCES, ParameterSet

STATE_FILE = 'parameters.json'
AUDIT_FILE = 'audit.jsonl'
#: Size at which the audit log is rotated, bytes.
AUDIT_MAX_BYTES = 4 * 1024 * 1024
#: Rotated audit logs kept (``audit.jsonl.1`` ... ``.{AUDIT_KEEP}``).
AUDIT_KEEP = 4
STATE_VERSION = 1

#: Id of the nominal set a new store starts with.
NOMINAL_ID = 'nominal'
#: Allowed parameter set ids: 1-128 characters of letters, digits and ``._:-``.
ID_PATTERN = re.compile(r'^[A-Za-z0-9._:-]{1,128}$')


def default_state_dir():
    """``$XDG_STATE_HOME/rps_calib/controller`` (default ``~/.local/state/...``)."""
    return os.path.join(state_dir(), 'controller')


class StoreError(RuntimeError):
    """The state directory cannot be read or written (the message says which file)."""


@dataclasses.dataclass(frozen=True, eq=False)
class ParameterRecord:
    """One kinematic parameter set with provenance and calibration summary.

    Attributes
    ----------
    params : ParameterSet
        The 21 values (vector units: mm, rad).
    id : str
        Unique id of the set.
    source : str
        Provenance: ``'nominal'``, a file, a calibration run, ...
    created_ns : int
        When the set was made, ns since the epoch.
    std_devs : numpy.ndarray (21,) or None
        Standard deviations in vector units (mm, rad); None = unknown.
    rms_residual : float
        RMS of the calibration fit residuals, mm (0 if not from a calibration).
    predicted_max_error : float
        Predicted worst focus error over the workspace, mm (0 if unknown).
    record_count : int
        Measurement records used by the fit.
    summary : dict
        Further figures (JSON-able, SI units as received).
    """

    params: ParameterSet
    id: str
    source: str
    created_ns: int
    std_devs: np.ndarray = None
    rms_residual: float = 0.0
    predicted_max_error: float = 0.0
    record_count: int = 0
    summary: dict = dataclasses.field(default_factory=dict)

    @classmethod
    def nominal(cls, created_ns=0):
        """The nominal set (all zero), id :data:`NOMINAL_ID`."""
        return cls(ParameterSet.nominal(), NOMINAL_ID, 'nominal', int(created_ns))

    def to_json(self):
        """JSON-able dict; values exact (``repr`` floats) in vector units."""
        return {
            'id': self.id, 'source': self.source, 'created_ns': int(self.created_ns),
            'units': 'mm; rad for ' + ' '.join(ANGLE_PARAMS),
            'values': dict(zip(PARAM_NAMES, (float(v) for v in self.params.values))),
            'std_devs': (None if self.std_devs is None
                         else dict(zip(PARAM_NAMES, (float(v) for v in self.std_devs)))),
            'rms_residual_mm': float(self.rms_residual),
            'predicted_max_error_mm': float(self.predicted_max_error),
            'record_count': int(self.record_count), 'summary': self.summary,
        }

    @classmethod
    def from_json(cls, data):
        """Inverse of :meth:`to_json`; raises ValueError naming a bad field."""
        values = data['values']
        if set(values) != set(PARAM_NAMES):
            raise ValueError(f'record {data.get("id")!r}: values must name exactly the 21 '
                             'parameters')
        params = ParameterSet([values[n] for n in PARAM_NAMES])
        std = data.get('std_devs')
        std = None if std is None else np.array([std[n] for n in PARAM_NAMES], dtype=float)
        return cls(params, str(data['id']), str(data['source']), int(data['created_ns']),
                   std, float(data['rms_residual_mm']), float(data['predicted_max_error_mm']),
                   int(data['record_count']), dict(data.get('summary') or {}))


# ------------------------------------------------------------------------------------------
# Validation
# ------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class ValidationLimits:
    """Acceptance limits for a new parameter set.

    Attributes
    ----------
    tolerance_multiple : float
        |value| of every parameter must not exceed this multiple of its docs/model.md
        tolerance band half-width (:data:`~rps_calib.model.parameters.TOLERANCES`).
    max_rms_residual : float
        Largest calibration RMS residual, mm.
    max_predicted_error : float
        Largest predicted worst focus error, mm.
    """

    tolerance_multiple: float = 3.0
    max_rms_residual: float = 1.0
    max_predicted_error: float = 1.0

    def __post_init__(self):
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f'ValidationLimits.{field.name} must be a finite number > 0, '
                                 f'got {value!r}')


@dataclasses.dataclass(frozen=True)
class Validation:
    """Outcome of :func:`validate_record`: ``ok`` and the reasons it is not."""

    ok: bool
    reasons: tuple = ()

    @property
    def message(self):
        """The reasons joined with ``'; '`` (empty when ok)."""
        return '; '.join(self.reasons)


def _file_units(name, value):
    return (math.degrees(value), 'deg') if name in ANGLE_PARAMS else (value, 'mm')


def validate_record(record, limits=ValidationLimits(), known_ids=()):
    """Check a candidate set against ``limits``; return a :class:`Validation`.

    Rules: the id is well formed (:data:`ID_PATTERN`) and new (not in ``known_ids``);
    every value within ``tolerance_multiple`` x its tolerance band; std devs (if given)
    finite and >= 0; RMS residual and predicted error finite, >= 0 and under their
    limits. (Values are finite by construction of :class:`ParameterSet`.)
    """
    reasons = []
    if not ID_PATTERN.fullmatch(record.id or ''):
        reasons.append(f'id {clip_text(record.id, 40)!r} is not 1-128 characters of letters, '
                       "digits, '.', '_', ':', '-'")
    elif record.id in known_ids:
        reasons.append(f'id {clip_text(record.id, 40)!r} is already in the history (use '
                       'rollback to reactivate it)')
    bound = TOLERANCES * limits.tolerance_multiple
    for i in np.flatnonzero(np.abs(record.params.values) > bound):
        name = PARAM_NAMES[i]
        value, unit = _file_units(name, float(record.params.values[i]))
        limit, _ = _file_units(name, float(bound[i]))
        reasons.append(f'{name} = {value:.6g} {unit} is outside ±{limit:.6g} {unit} '
                       f'({limits.tolerance_multiple:g} x the tolerance band)')
    if record.std_devs is not None:
        std = np.asarray(record.std_devs, dtype=float)
        if std.shape != (len(PARAM_NAMES),):
            reasons.append(f'std_devs: {std.size} values, expected {len(PARAM_NAMES)}')
        else:
            for i in np.flatnonzero(~(np.isfinite(std) & (std >= 0))):
                reasons.append(f'std_dev of {PARAM_NAMES[i]} = {float(std[i])} is not a finite '
                               'number >= 0')
    for label, value, limit in (
            ('rms_residual', record.rms_residual, limits.max_rms_residual),
            ('predicted_max_error', record.predicted_max_error, limits.max_predicted_error)):
        if not (math.isfinite(value) and value >= 0):
            reasons.append(f'{label} = {value!r} mm is not a finite number >= 0')
        elif value > limit:
            reasons.append(f'{label} = {value:.6g} mm exceeds the limit {limit:g} mm')
    if record.record_count < 0:
        reasons.append(f'record_count = {record.record_count} is negative')
    return Validation(not reasons, tuple(reasons))


# ------------------------------------------------------------------------------------------
# Store
# ------------------------------------------------------------------------------------------
def fsync_path(path):
    """Flush a file's or a folder's entries to disk (``os.fsync`` on a read-only handle)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write_text(path, text):
    """Replace ``path`` by ``text`` atomically (temp file, fsync, rename, dir fsync).

    On any failure (a full disk: ENOSPC) the temporary file is removed and ``path`` keeps
    its old content; an ``OSError`` is raised with ``filename`` = ``path`` (a write error
    of the stream has none), so that the refusal can name the file.
    """
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    tmp = f'{path}.{os.getpid()}.tmp'
    try:
        with open(tmp, 'w', encoding='utf-8') as stream:
            stream.write(text)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(exc, OSError) and exc.filename is None:
            raise OSError(exc.errno, exc.strerror, path) from exc
        raise
    fsync_path(directory)


def _quoted(value):
    """An audit field: text clipped and made printable, other values unchanged."""
    return clip_text(value) if isinstance(value, str) else value


class ParameterStore:
    """Active set, history and nonces of the controller, persisted in ``state_dir``.

    Parameters
    ----------
    state_dir : path
        Directory of :data:`STATE_FILE` and :data:`AUDIT_FILE` (made if missing, 0700).
    clock : callable, optional
        Returns the current time in ns since the epoch (default ``time.time_ns``).

    Raises
    ------
    StoreError
        The state file exists but cannot be read or parsed: the store refuses to start
        from nominal silently (move the file away to do that).
    """

    def __init__(self, state_dir, clock=None):
        self._clock = clock or time.time_ns
        self.state_dir = os.fspath(state_dir)
        self.state_path = os.path.join(self.state_dir, STATE_FILE)
        self.audit_path = os.path.join(self.state_dir, AUDIT_FILE)
        try:
            os.makedirs(self.state_dir, mode=0o700, exist_ok=True)
        except OSError as exc:
            raise StoreError(f'state directory {self.state_dir}: {exc.strerror}') from None
        if os.path.exists(self.state_path):
            self._load()
            self.restored = True
            self.audit('restore', id=self._active_id, history=len(self._history))
        else:
            record = ParameterRecord.nominal(self._clock())
            self._history = [record]
            self._active_id = record.id
            self.nonces = NonceLedger()
            self._save()
            self.restored = False
            self.audit('init', id=record.id, source=record.source)

    # -- queries ---------------------------------------------------------------------------
    @property
    def active(self):
        """The active :class:`ParameterRecord`."""
        return self.get(self._active_id)

    @property
    def history(self):
        """Every record held, oldest first (tuple)."""
        return tuple(self._history)

    @property
    def ids(self):
        """Ids of the history, oldest first."""
        return tuple(r.id for r in self._history)

    def get(self, set_id):
        """The record with id ``set_id``; KeyError if it is not in the history."""
        for record in self._history:
            if record.id == set_id:
                return record
        raise KeyError(set_id)

    # -- changes ---------------------------------------------------------------------------
    def apply(self, record, **audit_fields):
        """Make ``record`` (validated by the caller) active, persist, and log it."""
        if record.id in self.ids:
            raise ValueError(f'id {record.id!r} is already in the history')
        previous = self._active_id
        self._history.append(record)
        self._active_id = record.id
        try:
            self._save()
        except StoreError:
            self._history.pop()
            self._active_id = previous
            raise
        self.audit('apply', id=record.id, source=record.source, previous=previous,
                   **audit_fields)
        return record

    def rollback(self, set_id, **audit_fields):
        """Reactivate the history entry ``set_id``; KeyError if unknown."""
        record = self.get(set_id)
        previous = self._active_id
        self._active_id = record.id
        try:
            self._save()
        except StoreError:
            self._active_id = previous
            raise
        self.audit('rollback', id=record.id, previous=previous, **audit_fields)
        return record

    def consume_nonce(self, nonce, stamp_ns, window_ns):
        """Record a hand-off nonce, forget those older than ``window_ns``, persist."""
        self.nonces.add(nonce, stamp_ns)
        self.nonces.prune(self._clock() - int(window_ns))
        self._save()

    def audit(self, event, **fields):
        """Append one JSON line ``{time, time_ns, event, **fields}`` to the audit log.

        Every text field is quoted through :func:`~rps_calib.model.bounds.clip_text` (at
        most :data:`~rps_calib.model.bounds.QUOTE_MAX` characters, control characters
        replaced), so an entry stays one short line whatever a request carried. When the
        log has reached :data:`AUDIT_MAX_BYTES` it is rotated first: ``audit.jsonl`` becomes
        ``audit.jsonl.1`` (the older ones shift up to ``.{AUDIT_KEEP}``, the oldest is
        dropped), so the log takes at most ``(AUDIT_KEEP + 1) x AUDIT_MAX_BYTES`` on disk.
        """
        now = self._clock()
        stamp = datetime.datetime.fromtimestamp(now / 1e9, tz=datetime.timezone.utc)
        entry = {'time': stamp.isoformat(timespec='milliseconds'), 'time_ns': now,
                 'event': event, **{k: _quoted(v) for k, v in fields.items()}}
        line = json.dumps(entry, sort_keys=False, default=str) + '\n'
        try:
            self._rotate_audit()
            fd = os.open(self.audit_path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o600)
            try:
                os.write(fd, line.encode('utf-8'))
                os.fsync(fd)
            finally:
                os.close(fd)
        except OSError as exc:
            raise StoreError(f'audit log {self.audit_path}: {exc.strerror}') from None

    def _rotate_audit(self):
        try:
            size = os.stat(self.audit_path).st_size
        except FileNotFoundError:
            return
        if size < AUDIT_MAX_BYTES:
            return
        for k in range(AUDIT_KEEP - 1, 0, -1):
            older = f'{self.audit_path}.{k}'
            if os.path.exists(older):
                os.replace(older, f'{self.audit_path}.{k + 1}')
        os.replace(self.audit_path, f'{self.audit_path}.1')
        fsync_path(self.state_dir)

    def read_audit(self):
        """Return the audit log entries (list of dicts), oldest first."""
        with open(self.audit_path, encoding='utf-8') as stream:
            return [json.loads(line) for line in stream if line.strip()]

    # -- persistence -----------------------------------------------------------------------
    def _save(self):
        state = {'version': STATE_VERSION, 'active_id': self._active_id,
                 'history': [r.to_json() for r in self._history],
                 'nonces': self.nonces.to_dict()}
        try:
            atomic_write_text(self.state_path, json.dumps(state, indent=1) + '\n')
        except OSError as exc:
            raise StoreError(f'state file {self.state_path}: cannot write ({exc.strerror})') \
                from None

    def _load(self):
        try:
            with open(self.state_path, encoding='utf-8') as stream:
                state = json.load(stream)
            if state.get('version') != STATE_VERSION:
                raise ValueError(f'version {state.get("version")!r}, expected {STATE_VERSION}')
            history = [ParameterRecord.from_json(r) for r in state['history']]
            active_id = str(state['active_id'])
            if active_id not in [r.id for r in history]:
                raise ValueError(f'active id {active_id!r} is not in the history')
            nonces = NonceLedger(state.get('nonces') or {})
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise StoreError(f'state file {self.state_path} is unreadable ({exc}); move it '
                             'away to start again from the nominal set') from None
        self._history, self._active_id, self.nonces = history, active_id, nonces
