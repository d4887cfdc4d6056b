"""
Plain message classes and their CDR encoders: messages as bytes without rclpy's objects.

The nodes and the direct engine build their messages with the same builders
(`cfc_common.messages`, `cfc_common.markers`), but constructing rclpy message objects
and converting them for rclpy's serializer costs 10 to 30 us per message, most of a
direct run's time and of a node's publish (`scripts/benchmark-messages`): the nodes
publish the encoders' bytes (a raw publish) and the direct engine writes them to its
bag. `plain_types` returns, for rclpy message classes, plain classes of the same shape
(same fields, defaults and constants, ``__slots__``, no type checks), and `encoder` a
CDR encoder per type, generated as Python source from the type's fields (as rosidl's
type support describes them) into ``struct.pack`` calls.

The bytes are those rclpy writes: little-endian CDR (encapsulation ``00 01 00 00``),
primitives aligned to their size from the start of the payload, strings as a uint32
length with the terminating NUL, sequences as a uint32 count. ``test/test_cdr.py``
checks every message cfc publishes, byte for byte, against ``serialize_message``.
"""

import array
import importlib
import re
import struct

# rosidl's Python type names -> (struct code, size)
_PRIMITIVES = {
    'boolean': ('?', 1), 'octet': ('B', 1), 'char': ('B', 1), 'uint8': ('B', 1),
    'int8': ('b', 1), 'int16': ('h', 2), 'uint16': ('H', 2), 'int32': ('i', 4),
    'uint32': ('I', 4), 'int64': ('q', 8), 'uint64': ('Q', 8), 'float': ('f', 4),
    'double': ('d', 8),
}
_SEQUENCE = re.compile(r'^sequence<([^,>]+)(?:, *\d+)?>$')
_ARRAY = re.compile(r'^(.+)\[(\d+)\]$')
_BOUNDED_STRING = re.compile(r'^string<=\d+$')


def message_class(type_name):
    """Return the rclpy message class of ``pkg/Type`` or ``pkg/msg/Type``."""
    parts = type_name.split('/')
    return getattr(importlib.import_module(f'{parts[0]}.msg'), parts[-1])


def _fields(cls):
    return list(cls.get_fields_and_field_types().items())


_ZERO_TUPLES = {}


def _zeros(count, code):
    """Return the one shared tuple of ``count`` zeros of struct ``code``."""
    return _ZERO_TUPLES.setdefault((count, code), (0.0 if code in 'fd' else 0,) * count)


def _plain_default(value, type_text):
    if isinstance(value, (list, tuple)):
        return list(value)
    if isinstance(value, array.array):
        return bytes(value) if value.typecode == 'B' else list(value)
    if hasattr(value, 'tolist'):  # a numpy array of a fixed-size array field
        values = tuple(value.tolist())
        fixed = _ARRAY.match(type_text)
        if fixed and fixed.group(1) in _PRIMITIVES and not any(values):
            return _zeros(len(values), _PRIMITIVES[fixed.group(1)][0])
        return values
    return value


class _Types:
    """A namespace of plain classes, one per rclpy message class, made on first use."""

    def __init__(self):
        self._classes = {}

    def plain(self, cls):
        """Return the plain class of an rclpy message class."""
        key = (cls.__module__, cls.__name__)
        if key not in self._classes:
            self._classes[key] = None  # recursion guard for a type that contains itself
            self._classes[key] = self._make(cls)
        return self._classes[key]

    def _make(self, cls):
        default = cls()
        names, lines, scope = [], [], {}
        for name, type_text in _fields(cls):
            names.append(name)
            base = type_text
            if _SEQUENCE.match(type_text) or _ARRAY.match(type_text) \
                    or type_text in _PRIMITIVES or type_text == 'string' \
                    or _BOUNDED_STRING.match(type_text):
                value = _plain_default(getattr(default, name), type_text)
                if isinstance(value, list):
                    lines.append(f'    self.{name} = list({name}) if {name} is not None else []')
                else:
                    scope[f'_default_{name}'] = value
                    lines.append(f'    self.{name} = _default_{name} if {name} is None '
                                 f'else {name}')
            else:
                nested = self.plain(message_class(base))
                scope[f'_class_{name}'] = nested
                lines.append(f'    self.{name} = _class_{name}() if {name} is None else {name}')
        arguments = ''.join(f', {name}=None' for name in names)
        source = f'def __init__(self{arguments}):\n' + ('\n'.join(lines) or '    pass') + '\n'
        exec(compile(source, f'<plain {cls.__name__}>', 'exec'), scope)  # noqa: S102
        attributes = {'__slots__': tuple(names), '__init__': scope['__init__'],
                      '__module__': 'cfc_common.cdr', 'ros_class': cls}
        attributes.update({key: value for key, value in vars(cls).items()
                           if key.isupper() and isinstance(value, (int, float, str))})
        return type(cls.__name__, (), attributes)


class _Namespace:
    """Attribute access to the plain classes of a set of rclpy classes, by class name."""

    def __init__(self, types, classes):
        for cls in classes:
            setattr(self, cls.__name__, types.plain(cls))


_TYPES = _Types()


def plain_types(*classes):
    """Return a namespace of the plain classes of ``classes`` (and of what they contain)."""
    return _Namespace(_TYPES, classes)


class _Writer:
    """
    Generates the source of one encoder.

    The offset from the payload's start is known modulo ``mod`` (1, 2, 4 or 8) as
    ``res``: fixed fields are padded at generation time while it is known, and aligned at
    run time after a string or a sequence, whose length only the message knows.
    """

    def __init__(self):
        self.lines = []
        self.formats = []  # pending fixed-size fields: struct codes and expressions
        self.values = []
        self.counter = 0
        self.mod, self.res = 8, 0
        self.structs = {}  # struct codes -> name in the encoder's scope
        self.constants = {}  # name -> value in the encoder's scope

    def name(self, stem):
        self.counter += 1
        return f'_{stem}{self.counter}'

    def struct(self, codes):
        """Return the name of a precompiled ``struct.Struct`` of ``codes`` in the scope."""
        name = self.structs.setdefault(codes, f'_struct{len(self.structs)}')
        return name

    def flush(self, indent):
        if self.formats:
            values = ', '.join(self.values)
            pack = self.struct('<' + ''.join(self.formats))
            self.lines.append(f'{indent}out += {pack}.pack({values})')
            self.formats, self.values = [], []

    def unknown(self):
        self.mod, self.res = 1, 0

    def align(self, size, indent):
        """Make the offset a multiple of ``size``."""
        if size <= self.mod:
            pad = (-self.res) % size
            if pad:
                self.formats.append(f'{pad}x')
            self.res = (self.res + pad) % self.mod
        else:
            self.flush(indent)
            self.lines.append(f'{indent}out += _ZEROS[:(4 - len(out)) % {size}]')
            self.mod, self.res = size, 0

    def advance(self, size):
        self.res = (self.res + size) % self.mod

    def primitive(self, code, size, expression, indent):
        self.align(size, indent)
        self.formats.append(code)
        self.values.append(expression)
        self.advance(size)

    def string(self, expression, indent):
        self.align(4, indent)
        self.flush(indent)
        # Frame ids and names repeat: their encoding is cached.
        self.lines.append(f'{indent}out += _STRINGS.get({expression}) or _string({expression})')
        self.unknown()

    def field(self, type_text, expression, indent):
        sequence = _SEQUENCE.match(type_text)
        fixed = _ARRAY.match(type_text)
        if type_text in _PRIMITIVES:
            self.primitive(*_PRIMITIVES[type_text], expression, indent)
        elif type_text == 'string' or _BOUNDED_STRING.match(type_text):
            self.string(expression, indent)
        elif sequence or fixed:
            element = (sequence or fixed).group(1)
            items = self.name('items')
            if sequence:
                self.align(4, indent)
                self.flush(indent)
                self.lines.append(f'{indent}{items} = {expression}')
                self.lines.append(f'{indent}out += _pack("<I", len({items}))')
                self.advance(4)
            else:
                self.flush(indent)
                self.lines.append(f'{indent}{items} = {expression}')
            if fixed and element in _PRIMITIVES and element != 'uint8':
                # A fixed array (a covariance): its default is packed once.
                code, size = _PRIMITIVES[element]
                count = int(fixed.group(2))
                self.align(size, indent)
                self.flush(indent)
                default = self.name('default')
                self.constants[default] = _zeros(count, code)
                self.constants[default + '_bytes'] = struct.pack(f'<{count}{code}',
                                                                 *self.constants[default])
                pack = self.struct(f'<{count}{code}')
                self.lines.append(f'{indent}out += {default}_bytes if {items} is {default} '
                                  f'else {pack}.pack(*{items})')
                self.advance(size * count)
                return
            if element in _PRIMITIVES:
                code, size = _PRIMITIVES[element]
                if sequence:
                    # An empty sequence of doubles is not padded: rclpy aligns per element.
                    self.lines.append(f'{indent}if {items}:')
                    inner = indent + '    '
                    saved = (self.mod, self.res)
                    self.align(size, inner)
                    self.flush(inner)
                    self.mod, self.res = saved
                    target = inner
                else:
                    self.align(size, indent)
                    self.flush(indent)
                    target = indent
                if code == 'B':
                    self.lines.append(f'{target}out += bytes({items})')
                else:
                    self.lines.append(
                        f'{target}out += _pack("<%d{code}" % len({items}), *{items})')
                if sequence:
                    self.unknown()
                else:
                    self.advance(size * int(fixed.group(2)))
            else:
                item = self.name('item')
                self.lines.append(f'{indent}for {item} in {items}:')
                self.unknown()
                self.field(element, item, indent + '    ')
                self.flush(indent + '    ')
                self.unknown()
        else:
            for name, nested_type in _fields(message_class(type_text)):
                self.field(nested_type, f'{expression}.{name}', indent)


_ENCODERS = {}
_STRINGS = {}  # text -> its CDR encoding, for the strings that repeat (at most _MAX_STRINGS)
_MAX_STRINGS = 4096


def _string(text):
    data = text.encode()
    data = struct.pack('<I', len(data) + 1) + data + b'\0'
    if len(_STRINGS) < _MAX_STRINGS:
        _STRINGS[text] = data
    return data


def encoder(cls):
    """
    Return ``encode(message) -> bytes`` for messages of the rclpy class ``cls``.

    ``message`` may be an rclpy message or one of its `plain_types`: the encoder reads
    attributes only.
    """
    key = (cls.__module__, cls.__name__)
    if key not in _ENCODERS:
        writer = _Writer()
        for name, type_text in _fields(cls):
            writer.field(type_text, f'm.{name}', '    ')
        writer.flush('    ')
        source = ('def encode(m):\n    out = bytearray(b"\\x00\\x01\\x00\\x00")\n'
                  + '\n'.join(writer.lines) + '\n    return bytes(out)\n')
        scope = {'_pack': struct.pack, '_ZEROS': bytes(8), '_STRINGS': _STRINGS,
                 '_string': _string}
        scope.update({name: struct.Struct(codes) for codes, name in writer.structs.items()})
        scope.update(writer.constants)
        exec(compile(source, f'<cdr {cls.__name__}>', 'exec'), scope)  # noqa: S102
        _ENCODERS[key] = scope['encode']
    return _ENCODERS[key]
