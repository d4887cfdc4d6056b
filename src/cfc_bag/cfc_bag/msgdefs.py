"""
Complete message definitions in rosbag2's ``ros2msg`` encoding, from installed .msg files.

The same text rosbag2 (Jazzy, ``LocalMessageDefinitionSource``) stores as an MCAP schema:
the type's .msg text, then for each dependency, depth first and in sorted order, a line
of 80 ``=``, a line ``MSG: <pkg>/<Type>`` as the field names it, and that type's text.
"""

import json
import os
import re
import sys

from cfc_common import cdr

_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVES = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16',
               'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string'}
DELIMITER = '=' * 80 + '\n'


def _share_dirs():
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    return [os.path.join(prefix, 'share') for prefix in prefixes]


def _read_definition(type_name):
    parts = type_name.split('/')
    if len(parts) == 2:
        package, namespace, name = parts[0], 'msg', parts[1]
    elif len(parts) == 3:
        package, namespace, name = parts
    else:
        raise ValueError(f'invalid message type name {type_name!r}')
    for share in _share_dirs():
        path = os.path.join(share, package, namespace, name + '.msg')
        if os.path.isfile(path):
            with open(path) as handle:
                return handle.read(), package
    raise LookupError(f'no .msg definition of {type_name} installed')


def _dependencies(text, package):
    found = set()
    for match in _FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in _PRIMITIVES:
            continue
        found.add(field_type if '/' in field_type else f'{package}/{field_type}')
    return sorted(found)


def full_definition(type_name):
    """
    Return the complete ``ros2msg`` definition of ``type_name`` (e.g. ``std_msgs/msg/Header``).

    Raises
    ------
    LookupError
        When a definition is not installed.

    """
    seen = set()

    def append(name, depth):
        if depth <= 0:
            raise LookupError(f'definition of {type_name} nests too deep')
        text, package = _read_definition(name)
        result = text
        for dependency in _dependencies(text, package):
            if dependency not in seen:
                seen.add(dependency)
                result += '\n' + DELIMITER + f'MSG: {dependency}\n' + append(dependency, depth - 1)
        return result

    return append(type_name, 50)


def type_hash(type_name):
    """
    Return the RIHS01 type hash of an installed type (``pkg/msg/Type``).

    rosidl writes it beside the .msg file, in ``share/<pkg>/msg/<Type>.json``.
    """
    package, namespace, name = type_name.split('/')
    for share in _share_dirs():
        path = os.path.join(share, package, namespace, name + '.json')
        if os.path.isfile(path):
            with open(path) as handle:
                for entry in json.load(handle)['type_hashes']:
                    if entry['type_name'] == type_name:
                        return entry['hash_string']
    raise LookupError(f'no type hash of {type_name} installed')


message_class = cdr.message_class  # the Python class of ``pkg/Type`` or ``pkg/msg/Type``


def type_name_of(cls):
    """Return the ``pkg/msg/Type`` name of a message class (rclpy's)."""
    return f'{cls.__module__.split(".")[0]}/msg/{cls.__name__}'
