"""Signed hand-off of a kinematic parameter set (HMAC-SHA256, nonce, timestamp).

The ROS 2 wheels used here have no DDS security, so any participant on the domain could
publish a parameter set. The calibration server therefore signs what it hands to the
controller with a key both read from a file that only their owner may read (mode 0600),
and the controller verifies the signature, refuses a nonce it has seen before and a
signature stamp outside its time window. A real deployment should also enable SROS2
(DDS security: authentication, access control, encryption).

What is signed (:class:`SignedFields`) is the content of a
``rps_calib_msgs/KinematicParameters`` message exactly as transmitted (SI units): id,
source, created stamp, signing stamp, names, values, std devs, the calibration summary
fields and the nonce. :func:`canonical_bytes` serialises them unambiguously (floats as
``float.hex``, so equal bits give equal bytes and NaN cannot hide in a rounding).

Key file: the key as hexadecimal text (at least :data:`MIN_KEY_BYTES` bytes), a regular
file owned by the current user with no group/other permission bits. :func:`ensure_key`
creates one atomically; :func:`load_key` refuses anything else with a clear error.

Examples
--------
>>> key = bytes(range(32))
>>> fields = SignedFields(id='cal-1', source='test', created_ns=1, stamp_ns=2,
...                       names=('d1x',), values=(0.001,), nonce='n1')
>>> signature = sign(fields, key)
>>> verify(fields, signature, key).ok
True
>>> verify(fields, '0' * 64, key).code
'bad_signature'
"""
import dataclasses
import hashlib
import hmac
import json
import os
import secrets
import stat
import time

from rps_calib.handoff.state import state_dir

#: Bytes of a key made by :func:`ensure_key`; also the least a key file may hold.
KEY_BYTES = 32
MIN_KEY_BYTES = 32

#: Default largest age of a signature, s, for :func:`verify` callers (the controller).
DEFAULT_MAX_AGE = 300.0
#: Largest time a signature stamp may lie in the future (clock skew), s.
DEFAULT_MAX_SKEW = 5.0

#: Environment variable naming the key file (overrides :func:`default_key_path`).
KEY_ENV = 'RPS_CALIB_HANDOFF_KEY'

#: What a signature is for (:attr:`SignedFields.purpose`): a set handed to the controller
#: (ApplyParameters) or the controller's publication of its active set
#: (``/rps/kinematic_parameters``). Each is signed under its own context string, so a
#: signature made for one can never pass as the other (a captured hand-off republished as
#: the active set fails).
HANDOFF = 'handoff'
ACTIVE_SET = 'active_set'
#: A request to reactivate a set of the controller's history (only ``id``, ``stamp_ns``
#: and ``nonce`` are set; see :func:`rollback_fields`).
ROLLBACK = 'rollback'
#: The controller's publication of its qualification (``/rps/qualification``, a JSON
#: document; see :func:`sign_document`).
QUALIFICATION = 'qualification'
_CONTEXTS = {HANDOFF: 'rps_calib.handoff.v1', ACTIVE_SET: 'rps_calib.active_set.v1',
             ROLLBACK: 'rps_calib.rollback.v1', QUALIFICATION: 'rps_calib.qualification.v1'}
#: Key of the signature entry of a signed JSON document (:func:`sign_document`).
SIGNATURE_KEY = 'signature'


class KeyFileError(ValueError):
    """The key file is missing, unsafe (mode, owner, type) or malformed."""


@dataclasses.dataclass(frozen=True)
class SignedFields:
    """The signed content of one hand-off, SI units as in the message.

    Attributes
    ----------
    id, source : str
        Parameter set id and provenance.
    created_ns : int
        When the set was made, ns since the epoch.
    stamp_ns : int
        When it was signed (the message header stamp), ns since the epoch.
    names : tuple of str
        Parameter names, in the order of ``values``.
    values, std_devs : tuple of float
        Values and standard deviations, m or rad (``std_devs`` may be empty).
    rms_residual, predicted_max_error : float
        Calibration summary, m (0 when not from a calibration).
    record_count : int
        Records used by the fit.
    summary_json : str
        Further summary figures, a JSON object as text.
    nonce : str
        Single-use value; see :func:`new_nonce`.
    purpose : str
        :data:`HANDOFF` (default) or :data:`ACTIVE_SET`; bound into the signature.
    """

    id: str
    source: str
    created_ns: int
    stamp_ns: int
    names: tuple
    values: tuple
    std_devs: tuple = ()
    rms_residual: float = 0.0
    predicted_max_error: float = 0.0
    record_count: int = 0
    summary_json: str = ''
    nonce: str = ''
    purpose: str = HANDOFF


@dataclasses.dataclass(frozen=True)
class Verification:
    """Outcome of :func:`verify`.

    Attributes
    ----------
    ok : bool
    code : str
        ``'ok'``, ``'unsigned'``, ``'malformed_signature'``, ``'bad_signature'``,
        ``'no_nonce'``, ``'replayed'``, ``'stale'`` or ``'future'``.
    message : str
        Human-readable reason; empty when ok.
    """

    ok: bool
    code: str
    message: str = ''


def canonical_bytes(fields):
    """Serialise ``fields`` (:class:`SignedFields`) to the bytes that are signed.

    A JSON array in a fixed field order, with every float as ``float.hex`` (exact, and
    NaN/inf spelled out), prefixed by the context string of ``fields.purpose`` so that the
    bytes cannot be mistaken for another protocol's or another purpose's.
    """
    def floats(seq):
        return [float(v).hex() for v in seq]

    if fields.purpose not in _CONTEXTS:
        raise ValueError(f'purpose: {fields.purpose!r}, expected one of {sorted(_CONTEXTS)}')
    body = [
        _CONTEXTS[fields.purpose],
        str(fields.id), str(fields.source), int(fields.created_ns), int(fields.stamp_ns),
        [str(n) for n in fields.names], floats(fields.values), floats(fields.std_devs),
        float(fields.rms_residual).hex(), float(fields.predicted_max_error).hex(),
        int(fields.record_count), str(fields.summary_json), str(fields.nonce),
    ]
    return json.dumps(body, ensure_ascii=True, separators=(',', ':')).encode('ascii')


def sign(fields, key):
    """Return the hex HMAC-SHA256 of :func:`canonical_bytes` of ``fields`` under ``key``."""
    _check_key_bytes(key)
    return hmac.new(key, canonical_bytes(fields), hashlib.sha256).hexdigest()


def new_nonce():
    """Return a fresh random nonce (32 hex characters, 128 bits)."""
    return secrets.token_hex(16)


def now_ns():
    """Current wall-clock time, ns since the epoch."""
    return time.time_ns()


def verify(fields, signature, key, *, seen_nonces=None, max_age=None,
           max_skew=DEFAULT_MAX_SKEW, now=None):
    """Check a hand-off's signature, nonce and signing stamp.

    Parameters
    ----------
    fields : SignedFields
        The content as received.
    signature : str
        Hex HMAC-SHA256 as received; empty means unsigned.
    key : bytes
        The shared key (:func:`load_key`).
    seen_nonces : container of str, optional
        Nonces already used (e.g. a :class:`NonceLedger`); a nonce in it is a replay.
        The caller records the nonce of an accepted hand-off.
    max_age : float, optional
        Largest age of ``fields.stamp_ns`` relative to ``now``, s. None: no age check.
    max_skew : float
        Largest time the stamp may lie after ``now``, s (checked with ``max_age``).
    now : int, optional
        Current time, ns since the epoch (default :func:`now_ns`).

    Returns
    -------
    Verification
        The first failing check in the order: signed, well-formed, signature matches,
        nonce present, nonce unused, stamp in the time window.
    """
    signature = str(signature or '').strip().lower()
    if not signature:
        return Verification(False, 'unsigned', 'hand-off is unsigned (empty signature)')
    if len(signature) != 64 or any(c not in '0123456789abcdef' for c in signature):
        return Verification(False, 'malformed_signature',
                            'signature is not 64 hex characters (HMAC-SHA256)')
    expected = sign(fields, key)
    if not hmac.compare_digest(expected, signature):
        return Verification(False, 'bad_signature',
                            'signature does not match the content (wrong key or altered set)')
    if not fields.nonce:
        return Verification(False, 'no_nonce', 'hand-off carries no nonce')
    if seen_nonces is not None and fields.nonce in seen_nonces:
        return Verification(False, 'replayed',
                            f'nonce {fields.nonce!r} was used before: replayed hand-off')
    if max_age is not None:
        now = now_ns() if now is None else int(now)
        age = (now - int(fields.stamp_ns)) * 1e-9
        if age > max_age:
            return Verification(False, 'stale', f'signature stamp is {age:.1f} s old '
                                f'(limit {max_age:g} s)')
        if -age > max_skew:
            return Verification(False, 'future', f'signature stamp lies {-age:.1f} s in the '
                                f'future (limit {max_skew:g} s)')
    return Verification(True, 'ok')


class NonceLedger:
    """Nonces seen, with their signing stamps (ns), forgetting those past the age window.

    A nonce older than the controller's ``max_age`` is refused as stale anyway, so only
    the window needs remembering. ``in`` tests membership.

    Parameters
    ----------
    entries : mapping of str to int, optional
        Initial ``{nonce: stamp_ns}`` (e.g. from :meth:`to_dict` of a persisted ledger).
    """

    def __init__(self, entries=None):
        self._entries = {str(k): int(v) for k, v in dict(entries or {}).items()}

    def __contains__(self, nonce):
        return nonce in self._entries

    def __len__(self):
        return len(self._entries)

    def add(self, nonce, stamp_ns):
        """Record ``nonce`` signed at ``stamp_ns`` (ns since the epoch)."""
        self._entries[str(nonce)] = int(stamp_ns)

    def prune(self, older_than_ns):
        """Forget nonces whose stamp is before ``older_than_ns``; return how many."""
        old = [k for k, v in self._entries.items() if v < older_than_ns]
        for k in old:
            del self._entries[k]
        return len(old)

    def to_dict(self):
        """Return ``{nonce: stamp_ns}`` (a copy)."""
        return dict(self._entries)


def rollback_fields(set_id, stamp_ns, nonce):
    """The :class:`SignedFields` of a rollback request to the set ``set_id``."""
    return SignedFields(id=str(set_id), source='', created_ns=0, stamp_ns=int(stamp_ns),
                        names=(), values=(), nonce=str(nonce), purpose=ROLLBACK)


class _StampGate:
    """A signature check under ``key`` that adopts only later signing stamps.

    The base of :class:`ActiveSetGate` and :class:`DocumentGate`: a publication passes when
    its signature verifies and its signing stamp is later than that of the one adopted
    before (:attr:`last_stamp_ns`), so that an old publication replayed by someone else
    does not roll the consumer back. ``what`` names the publication in the refusal.
    """

    def __init__(self, key, what):
        _check_key_bytes(key)
        self._key, self._what = key, what
        self.last_stamp_ns = None

    def _verify(self, fields, signature):
        """The :class:`Verification` of ``fields`` signed ``signature``, replays refused."""
        verdict = verify(fields, signature, self._key)
        if verdict.ok and self.last_stamp_ns is not None \
                and fields.stamp_ns <= self.last_stamp_ns:
            return Verification(False, 'replayed', 'signing stamp is not later than that of '
                                f'the {self._what} adopted before: an old publication '
                                'replayed')
        return verdict

    def _adopt(self, stamp_ns):
        self.last_stamp_ns = int(stamp_ns)


class ActiveSetGate(_StampGate):
    """What a consumer of ``/rps/kinematic_parameters`` adopts: the controller's sets only.

    A set is adopted when it carries a valid :data:`ACTIVE_SET` signature under the shared
    key (only the controller signs for that purpose; the calibration server's hand-off
    signatures are under :data:`HANDOFF` and do not pass) and its signing stamp is later
    than that of the set adopted before (an older publication of the controller replayed
    by someone else does not roll the consumer back). There is no age limit: the set is
    latched and a late subscriber gets a publication made long ago.

    Parameters
    ----------
    key : bytes
        The shared key (:func:`load_key`).
    """

    def __init__(self, key):
        super().__init__(key, 'set')

    def check(self, fields, signature):
        """Return the :class:`Verification` of a publication (``fields.purpose`` is forced)."""
        return self._verify(dataclasses.replace(fields, purpose=ACTIVE_SET), signature)

    def adopted(self, fields):
        """Record that the set of ``fields`` (checked ok) was adopted."""
        self._adopt(fields.stamp_ns)


def _document_fields(document, stamp_ns, nonce, purpose):
    body = {k: v for k, v in document.items() if k != SIGNATURE_KEY}
    text = json.dumps(body, sort_keys=True, separators=(',', ':'), allow_nan=True)
    return SignedFields(id='', source='', created_ns=0, stamp_ns=int(stamp_ns), names=(),
                        values=(), summary_json=text, nonce=str(nonce), purpose=purpose)


def sign_document(document, key, purpose=QUALIFICATION, stamp_ns=None):
    """A copy of the JSON mapping ``document`` with its signature entry added.

    The entry :data:`SIGNATURE_KEY` holds ``stamp_ns`` (signing time, ns since the epoch),
    a fresh ``nonce`` and ``hmac``, the :func:`sign` of the document's other entries as
    canonical JSON (sorted keys, no spaces) under ``purpose``'s context.
    """
    stamp_ns = now_ns() if stamp_ns is None else int(stamp_ns)
    nonce = new_nonce()
    signed = {k: v for k, v in document.items() if k != SIGNATURE_KEY}
    signed[SIGNATURE_KEY] = {'stamp_ns': stamp_ns, 'nonce': nonce, 'hmac': sign(
        _document_fields(document, stamp_ns, nonce, purpose), key)}
    return signed


class DocumentGate(_StampGate):
    """What a consumer of a signed JSON document (:func:`sign_document`) adopts.

    Like :class:`ActiveSetGate`: a document is adopted when its signature for ``purpose``
    verifies under the shared key and its signing stamp is later than that of the document
    adopted before (no age limit: the topic is latched).

    Parameters
    ----------
    key : bytes
        The shared key (:func:`load_key`).
    purpose : str
        What the document is (default :data:`QUALIFICATION`).
    """

    def __init__(self, key, purpose=QUALIFICATION):
        super().__init__(key, 'document')
        self._purpose = purpose

    def check(self, document):
        """Return the :class:`Verification` of the mapping ``document``."""
        entry = document.get(SIGNATURE_KEY) if isinstance(document, dict) else None
        if entry is None:
            return Verification(False, 'unsigned', f'no {SIGNATURE_KEY!r} entry')
        if not (isinstance(entry, dict) and isinstance(entry.get('hmac'), str)
                and isinstance(entry.get('nonce'), str)
                and type(entry.get('stamp_ns')) is int):
            return Verification(False, 'malformed_signature', f'{SIGNATURE_KEY!r} must hold '
                                'stamp_ns (integer), nonce and hmac (text)')
        fields = _document_fields(document, entry['stamp_ns'], entry['nonce'], self._purpose)
        return self._verify(fields, entry['hmac'])

    def adopted(self, document):
        """Record that ``document`` (checked ok) was adopted."""
        self._adopt(document[SIGNATURE_KEY]['stamp_ns'])


# ------------------------------------------------------------------------------------------
# Key file
# ------------------------------------------------------------------------------------------
def default_key_path():
    """Key file path: ``$RPS_CALIB_HANDOFF_KEY``, else ``$XDG_STATE_HOME/rps_calib/...``.

    The fallback is ``~/.local/state/rps_calib/handoff.key`` (XDG state directory).
    """
    if os.environ.get(KEY_ENV):
        return os.environ[KEY_ENV]
    return os.path.join(state_dir(), 'handoff.key')


def _check_key_bytes(key):
    if not isinstance(key, (bytes, bytearray)) or len(key) < MIN_KEY_BYTES:
        raise KeyFileError(f'hand-off key: expected at least {MIN_KEY_BYTES} bytes')


def _check_mode(path, st):
    if not stat.S_ISREG(st.st_mode):
        raise KeyFileError(f'hand-off key file {path}: not a regular file')
    if st.st_uid != os.geteuid():
        raise KeyFileError(f'hand-off key file {path}: owned by uid {st.st_uid}, not by '
                           f'this user (uid {os.geteuid()})')
    mode = stat.S_IMODE(st.st_mode)
    if mode & 0o077:
        raise KeyFileError(f'hand-off key file {path}: mode {mode:04o} lets others read it; '
                           f'it must be readable only by its owner (chmod 600 {path})')


def load_key(path):
    """Read the key (bytes) from ``path``, refusing an unsafe or malformed file.

    Raises
    ------
    KeyFileError
        Missing file, a symlink, not a regular file, not owned by this user, any
        group/other permission bit set, or content that is not hex of at least
        :data:`MIN_KEY_BYTES` bytes.
    """
    path = os.fspath(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
    except FileNotFoundError:
        raise KeyFileError(f'hand-off key file {path}: does not exist') from None
    except OSError as exc:
        raise KeyFileError(f'hand-off key file {path}: cannot open ({exc.strerror})') from None
    try:
        _check_mode(path, os.fstat(fd))
        text = os.read(fd, 4096).decode('ascii', errors='replace').strip()
    finally:
        os.close(fd)
    try:
        key = bytes.fromhex(text)
    except ValueError:
        raise KeyFileError(f'hand-off key file {path}: content is not hexadecimal') from None
    if len(key) < MIN_KEY_BYTES:
        raise KeyFileError(f'hand-off key file {path}: key has {len(key)} bytes, expected at '
                           f'least {MIN_KEY_BYTES}')
    return key


def ensure_key(path):
    """Make sure ``path`` holds a usable key, creating a random one (mode 0600) if absent.

    Creation is atomic: the key is written to a temporary file (0600) in the same
    directory, fsynced and hard-linked to ``path``; when another process created
    ``path`` first, its key is used. Missing directories are made with mode 0700.

    Returns
    -------
    str
        ``path`` (read the key with :func:`load_key`).

    Raises
    ------
    KeyFileError
        ``path`` exists but is unsafe or malformed (see :func:`load_key`).
    """
    path = os.fspath(path)
    if os.path.lexists(path):
        load_key(path)
        return path
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, mode=0o700, exist_ok=True)
    tmp = os.path.join(directory, f'.{os.path.basename(path)}.{os.getpid()}.'
                                  f'{secrets.token_hex(4)}.tmp')
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600)
    try:
        os.fchmod(fd, 0o600)
        os.write(fd, (secrets.token_hex(KEY_BYTES) + '\n').encode('ascii'))
        os.fsync(fd)
    finally:
        os.close(fd)
    try:
        os.link(tmp, path)
    except FileExistsError:
        pass
    finally:
        os.unlink(tmp)
    dir_fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)
    load_key(path)
    return path
