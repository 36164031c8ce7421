"""The hand-off of an identified parameter set to the controller.

:mod:`~rps_calib.handoff.signing` signs and verifies sets (HMAC-SHA256 with a shared key
file); :mod:`~rps_calib.handoff.parameter_store` keeps the controller's active set and
its history on disk. The signing names are re-exported here, where callers use them
(``from rps_calib import handoff; handoff.sign(...)``).
"""

from rps_calib.handoff.signing import (ACTIVE_SET, ActiveSetGate, DEFAULT_MAX_AGE,
                                       DEFAULT_MAX_SKEW, DocumentGate, HANDOFF, KEY_BYTES, KEY_ENV,
                                       MIN_KEY_BYTES, KeyFileError, NonceLedger,
                                       QUALIFICATION, ROLLBACK, rollback_fields,
                                       SIGNATURE_KEY, sign_document, SignedFields,
                                       Verification,
                                       canonical_bytes, default_key_path, ensure_key, load_key,
                                       new_nonce, now_ns, sign, verify)

__all__ = ['ACTIVE_SET', 'ActiveSetGate', 'DEFAULT_MAX_AGE', 'DEFAULT_MAX_SKEW',
           'DocumentGate', 'HANDOFF', 'KEY_BYTES', 'KEY_ENV', 'MIN_KEY_BYTES', 'KeyFileError',
           'NonceLedger', 'QUALIFICATION', 'ROLLBACK', 'rollback_fields', 'SIGNATURE_KEY',
           'sign_document',
           'SignedFields', 'Verification', 'canonical_bytes', 'default_key_path',
           'ensure_key', 'load_key', 'new_nonce', 'now_ns', 'sign', 'verify']
