"""Generic filling and flattening of rosidl Python messages, for round-trip tests."""

import importlib

_NUMERIC_TYPES = {
    'double': float, 'float': float,
    'int8': int, 'int16': int, 'int32': int, 'int64': int,
    'uint8': int, 'uint16': int, 'uint32': int, 'uint64': int,
    'octet': int, 'byte': int, 'char': int,
}


def message_types(module_name):
    """Return every message class of a generated ``<pkg>.msg`` module, sorted by name."""
    module = importlib.import_module(module_name)
    return [getattr(module, name) for name in sorted(dir(module))
            if hasattr(getattr(module, name), 'get_fields_and_field_types')]


def _class_of(type_name):
    package, name = type_name.split('/')
    return getattr(importlib.import_module(package + '.msg'), name)


def _sample_value(type_name, seed):
    if type_name.startswith('sequence<') and type_name.endswith('>'):
        element = type_name[len('sequence<'):-1]
        return [_sample_value(element, seed + k) for k in range(2)]
    if type_name in _NUMERIC_TYPES:
        return _NUMERIC_TYPES[type_name](seed % 100 + 1) + (0.25 if 'float' in type_name
                                                            or type_name == 'double' else 0)
    if type_name == 'boolean':
        return seed % 2 == 1
    if type_name == 'string':
        return f'value-{seed}'
    return fill_sample(_class_of(type_name)(), seed)


def fill_sample(message, seed=1):
    """Give every field of ``message`` a distinct, deterministic value; return it."""
    for index, (field, type_name) in enumerate(message.get_fields_and_field_types().items()):
        setattr(message, field, _sample_value(type_name, seed * 10 + index))
    return message


def to_plain(message):
    """Flatten a message into dicts, lists and scalars, for comparison and JSON."""
    if hasattr(message, 'get_fields_and_field_types'):
        return {field: to_plain(getattr(message, field))
                for field in message.get_fields_and_field_types()}
    if isinstance(message, (list, tuple)) or type(message).__name__ == 'array':
        return [to_plain(item) for item in message]
    return message
