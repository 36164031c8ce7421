"""Message definitions and type hashes of installed ROS 2 interface packages.

A rosbag2 MCAP schema holds the full text of a type's ``.msg`` file followed,
for every type it depends on (recursively, each once), by a line of 80 ``=``,
a line ``MSG: pkg/Type`` and that type's ``.msg`` text.  This module rebuilds
that text exactly as rosbag2's ``LocalMessageDefinitionSource`` does (file
text kept as is, comments included; dependencies in sorted order, depth first)
and reads the RIHS01 type hash that ``rosidl`` ships in
``share/<pkg>/msg/<Type>.json``.

Packages are looked up in ``$AMENT_PREFIX_PATH`` and then in the Python
prefix (where the ``ros-jazzy-*`` wheels put their ``share/`` directory); no
ROS package is imported.
"""
import functools
import json
import os
import re
import sys
from pathlib import Path

from rps_calib.io.bag.errors import DefinitionNotFoundError

_NAME = r'[a-zA-Z][a-zA-Z0-9_]*'
_TYPE_RE = re.compile(rf'^({_NAME})/(?:({_NAME})/)?({_NAME})$')
# The field-type pattern of rosbag2's local_message_definition_source.cpp.
_FIELD_TYPE_RE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string'))
#: The delimiter line between definitions in a schema.
DELIMITER = '=' * 80 + '\n'


def split_type_name(type_name):
    """Split ``pkg/msg/Type`` or ``pkg/Type`` into ``(pkg, 'msg', Type)``.

    Raises
    ------
    ValueError
        If the name does not have that form.
    """
    match = _TYPE_RE.match(type_name or '')
    if not match:
        raise ValueError(f'message type must look like pkg/msg/Type, got {type_name!r}')
    package, namespace, name = match.groups()
    return package, namespace or 'msg', name


def normalize_type_name(type_name):
    """Return the ``pkg/msg/Type`` form of a type name (the MCAP schema name)."""
    return '/'.join(split_type_name(type_name))


def search_prefixes():
    """Return the install prefixes searched for ``share/<pkg>``, in order."""
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    unique = []
    for prefix in prefixes:
        if prefix not in unique:
            unique.append(prefix)
    return [Path(p) for p in unique]


def find_interface_file(type_name, suffix):
    """Return ``share/<pkg>/<ns>/<Type><suffix>`` of the first prefix that has it.

    Raises
    ------
    DefinitionNotFoundError
        If no prefix has the file; the message lists the prefixes searched.
    """
    package, namespace, name = split_type_name(type_name)
    for prefix in search_prefixes():
        path = prefix / 'share' / package / namespace / f'{name}{suffix}'
        if path.is_file():
            return path
    searched = ', '.join(str(p) for p in search_prefixes())
    raise DefinitionNotFoundError(
        f'no {name}{suffix} for {type_name} in share/{package}/{namespace} of {searched} '
        '(build the interface package and source env.sh)')


def _dependencies(text, package):
    found = set()
    for match in _FIELD_TYPE_RE.finditer(text):
        field_type = match.group(1)
        if field_type in _PRIMITIVES:
            continue
        found.add(field_type if '/' in field_type else f'{package}/{field_type}')
    return sorted(found)


@functools.lru_cache(maxsize=None)
def _msg_text(type_name):
    return find_interface_file(type_name, '.msg').read_bytes().decode()


@functools.lru_cache(maxsize=None)
def message_definition(type_name):
    """Return the rosbag2 ``ros2msg`` schema text of a message type.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type`` (or ``pkg/Type``).

    Returns
    -------
    str
        The type's ``.msg`` text, then for each dependency not yet included
        (sorted, depth first): ``"\\n" + "=" * 80 + "\\nMSG: pkg/Type\\n" + text``.

    Raises
    ------
    DefinitionNotFoundError
        If a ``.msg`` file of the type or of a dependency is not installed.
    """
    seen = set()

    def append(name, depth):
        if depth <= 0:
            raise DefinitionNotFoundError(f'definition of {type_name} nests too deeply')
        text = _msg_text(name)
        result = text
        for dependency in _dependencies(text, split_type_name(name)[0]):
            if dependency not in seen:
                seen.add(dependency)
                nested = append(dependency, depth - 1)
                result += '\n' + DELIMITER + f'MSG: {dependency}\n' + nested
        return result

    return append(normalize_type_name(type_name), 50)


@functools.lru_cache(maxsize=None)
def type_description_hash(type_name):
    """Return the RIHS01 type hash of a message type from its ``.json`` description.

    Raises
    ------
    DefinitionNotFoundError
        If the ``.json`` file is missing or does not list the type's hash.
    """
    full_name = normalize_type_name(type_name)
    path = find_interface_file(full_name, '.json')
    for entry in json.loads(path.read_text()).get('type_hashes', []):
        if entry.get('type_name') == full_name:
            return entry['hash_string']
    raise DefinitionNotFoundError(f'{path} lists no type hash for {full_name}')
