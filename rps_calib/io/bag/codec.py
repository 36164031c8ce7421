"""CDR encoding and decoding of ROS 2 messages from their schema text, without ROS.

Uses mcap-ros2-support's dynamic (de)serializers built from a ``ros2msg``
schema (the text of :func:`~rps_calib.io.bag.definitions.message_definition`).
Decoded messages are plain objects with one attribute per field; encoders
accept such objects or nested dicts (missing fields take their defaults).
"""
import functools

from mcap.records import Schema
from mcap_ros2._dynamic import serialize_dynamic
from mcap_ros2.decoder import DecoderFactory

from rps_calib.io.bag.definitions import message_definition, normalize_type_name
from rps_calib.io.bag.errors import BagError


@functools.lru_cache(maxsize=None)
def _encoder(type_name, definition):
    encoders = serialize_dynamic(type_name, definition)
    if type_name not in encoders:
        raise BagError(f'schema of {type_name} could not be parsed')
    return encoders[type_name]


@functools.lru_cache(maxsize=None)
def _decoder(type_name, definition):
    schema = Schema(id=1, name=type_name, encoding='ros2msg', data=definition.encode())
    return DecoderFactory().decoder_for('cdr', schema)


def encode(type_name, message, definition=None):
    """Serialize a message (object or dict) to CDR bytes.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type``.
    message : object or dict
        Field values.
    definition : str, optional
        Schema text; the installed definition if omitted.
    """
    type_name = normalize_type_name(type_name)
    definition = message_definition(type_name) if definition is None else definition
    return bytes(_encoder(type_name, definition)(message))


def decode(type_name, data, definition=None):
    """Deserialize CDR bytes into an object with one attribute per field.

    Raises
    ------
    BagError
        If the bytes do not decode with the schema.
    """
    type_name = normalize_type_name(type_name)
    definition = message_definition(type_name) if definition is None else definition
    try:
        return _decoder(type_name, definition)(bytes(data))
    except Exception as exc:  # the dynamic decoder raises struct/Index/Value errors
        raise BagError(f'message of type {type_name} does not decode: {exc}') from None
