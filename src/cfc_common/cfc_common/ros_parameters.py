"""
ROS parameters declared from a frozen dataclass, so the dataclass stays the one owner.

A field's ``metadata`` gives its description (with units) and its range; `declare_dataclass`
declares one typed ROS parameter per field with a `ParameterDescriptor` carrying both, and
builds the dataclass from the values the node was given (its ``__post_init__`` validates).
"""

from dataclasses import fields, MISSING, replace

from cfc_core.diagnostics import DEFAULT_DIAGNOSTICS_RATE, DEFAULT_TF_RATE, MAX_DIAGNOSTICS_RATE
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)


def descriptor(description, value_range=(None, None), integer=False):
    """Return a ParameterDescriptor with a description and an optional inclusive range."""
    result = ParameterDescriptor(description=description)
    low, high = value_range
    if low is not None and high is not None:
        if integer:
            result.integer_range = [IntegerRange(from_value=int(low), to_value=int(high),
                                                 step=1)]
        else:
            result.floating_point_range = [FloatingPointRange(
                from_value=float(low), to_value=float(high), step=0.0)]
    return result


def declare_dataclass(node, cls, prefix=''):
    """
    Declare one ROS parameter per field of ``cls``; return ``cls`` built from their values.

    Parameters
    ----------
    node : rclpy.node.Node
        The node to declare on.
    cls : type
        A dataclass whose fields have defaults and ``metadata['description']`` (and
        optionally ``metadata['range']``).
    prefix : str
        Prepended to each parameter name, e.g. ``'controller.'``.

    """
    values = {}
    for spec in fields(cls):
        default = spec.default if spec.default is not MISSING else spec.default_factory()
        metadata = spec.metadata
        name = prefix + spec.name
        node.declare_parameter(name, default, descriptor(
            metadata.get('description', ''), metadata.get('range', (None, None)),
            integer=isinstance(default, int) and not isinstance(default, bool)))
        values[spec.name] = node.get_parameter(name).value
    return cls(**values)


def declare_live_dataclass(node, cls, prefix, apply):
    """
    Declare ``cls``'s fields as ROS parameters that may also be set while the node runs.

    As `declare_dataclass`; then a set of any of them (``ros2 param set``,
    ``scripts/cfc-param``, any parameter client) is checked as at start, by building
    ``cls`` with the new values: its ``__post_init__`` holds the ranges of the fields'
    metadata, the ones the descriptors carry (`cfc_core.parameters.check_ranges`). A
    value it refuses is refused with its reason and changes nothing; else ``apply(new)``
    gets the new dataclass before the node's next step (it may refuse too, raising
    ValueError), and the change is logged (and, like every set, published on
    /parameter_events). Returns the start-up dataclass.
    """
    current = [declare_dataclass(node, cls, prefix)]
    names = {prefix + spec.name: spec.name for spec in fields(cls)}

    def on_set(parameters):
        changes = {names[p.name]: p.value for p in parameters if p.name in names}
        if not changes:
            return SetParametersResult(successful=True)
        try:
            new = replace(current[0], **changes)
            apply(new)
        except (TypeError, ValueError) as error:
            return SetParametersResult(successful=False, reason=f'{prefix}{error}')
        old, current[0] = current[0], new
        for name, value in changes.items():
            node.get_logger().info(f'{prefix}{name}: {getattr(old, name)!r} -> {value!r} '
                                   '(from the next step)')
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set)
    return current[0]


def declare_formation_constants(node, formation, apply):
    """
    Declare the formation's constants as parameters that may be set while the node runs.

    One double parameter per constant (`Formation.constants`: ``formation.<a>-<b>.k``,
    ``.c``, ``formation.<f>-<r>.k_t``, ``formation.vehicle_repulsion.*``), with its
    range; a set is checked as
    a formation file is (`Formation.with_constants`), refused with the reason or passed
    as the new Formation to ``apply`` before the node's next step (which may refuse it,
    raising ValueError), and logged. Returns
    the formation with the start-up values (overrides included).
    """
    constants = formation.constants()
    for name, (value, description, value_range) in constants.items():
        node.declare_parameter(name, float(value), descriptor(description, value_range))
    current = [formation.with_constants(
        {name: node.get_parameter(name).value for name in constants})]

    def on_set(parameters):
        changes = {p.name: p.value for p in parameters if p.name in constants}
        if not changes:
            return SetParametersResult(successful=True)
        try:
            new = current[0].with_constants(changes)
            apply(new)  # may refuse too (ValueError): once the formation has changed
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        current[0] = new
        for name, value in changes.items():
            node.get_logger().info(f'{name}: {value!r} (from the next step)')
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set)
    return current[0]


def declare_value(node, name, default, description, value_range=(None, None)):
    """Declare one ROS parameter with a typed default, description and range; return it."""
    node.declare_parameter(name, default, descriptor(
        description, value_range,
        integer=isinstance(default, int) and not isinstance(default, bool)))
    return node.get_parameter(name).value


def declare_required_file(node, name, description):
    """
    Declare a string parameter naming a file that must be given; return its value.

    Raises
    ------
    ValueError
        ``parameter <name> is required`` when it was left empty.

    """
    value = declare_value(node, name, '', f'{description} (required).')
    if not value:
        raise ValueError(f'parameter {name} is required')
    return value


def declare_tf_rate(node):
    """Declare ``tf_rate`` (the vehicle's transform on /tf) and return it [Hz]."""
    return declare_value(
        node, 'tf_rate', DEFAULT_TF_RATE,
        'Rate of map -> <v>/base_link on /tf [Hz] of simulated time; 0: none, 100: every '
        'step.', (0.0, MAX_DIAGNOSTICS_RATE))


def declare_diagnostics_rate(node):
    """Declare ``diagnostics_rate`` (`cfc_core.diagnostics`) and return it [Hz]."""
    return declare_value(
        node, 'diagnostics_rate', DEFAULT_DIAGNOSTICS_RATE,
        'Rate of the diagnostic messages [Hz] of simulated time; 0: none, 100: every step.',
        (0.0, MAX_DIAGNOSTICS_RATE))
