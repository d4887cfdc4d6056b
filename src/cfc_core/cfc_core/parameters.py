"""
Physical parameters of one front-steered vehicle (SPEC section 2, seed Table 5-1).

`VehicleParameters` is the one owner of these numbers: the dynamics node declares its ROS
parameters from the fields below (description and range included), the orchestrator and
the tests build it from the same YAML file, and nothing else holds a copy.
"""

from dataclasses import asdict, dataclass, field, fields
from functools import cached_property
import math

from .checks import checked_number
from .yaml_io import check_keys, load_yaml

_NOT_IN_SEED = ' (not in the seed: SPEC section 2)'

# Parameters of the dynamics node that are not vehicle parameters; a parameter file may
# hold them beside the vehicle's.
NODE_PARAMETERS = ('update_rate', 'command_timeout', 'initial_x', 'initial_y', 'initial_yaw',
                   'use_sim_time')


def described(description, low=None, high=None):
    """
    Return dataclass field metadata: a description with units, and an inclusive range.

    `cfc_common.ros_parameters.declare_dataclass` declares each such field as a ROS
    parameter with this description and range; every parameter dataclass of the
    project uses it.
    """
    return {'description': description, 'range': (low, high)}


def check_ranges(instance):
    """
    Raise ValueError (one line, naming the field) for a field its declaration refuses.

    The one check of a parameter dataclass: a bool field must be true or false, every
    other field a finite number within its `described` range (`cfc_core.checks`), so
    the range the ROS parameter descriptors carry is the range an experiment file is
    checked against before a run starts and a live parameter set at run time.
    """
    for spec in fields(instance):
        value = getattr(instance, spec.name)
        if spec.type is bool or spec.type == 'bool':
            if not isinstance(value, bool):
                raise ValueError(f'{spec.name} must be true or false, not {value!r}')
            continue
        low, high = spec.metadata.get('range', (None, None))
        checked_number(value, spec.name, -math.inf if low is None else low,
                       math.inf if high is None else high)


def dataclass_from(cls, values, where):
    """
    Build the parameter dataclass ``cls`` from a file's mapping ``values`` (None: defaults).

    Unknown keys are refused (`cfc_core.yaml_io.check_keys`), an integer is taken for a
    float, and the dataclass's own checks (its ranges, `check_ranges`) hold. Raises
    ValueError of one line: ``<where>: unknown key ...`` or ``<where>.<field> must ...``.
    """
    values = values or {}
    check_keys(values, {spec.name for spec in fields(cls)}, where)
    try:
        return cls(**{key: float(value) if isinstance(value, int)
                      and not isinstance(value, bool) else value
                      for key, value in values.items()})
    except ValueError as error:
        raise ValueError(f'{where}.{error}') from None


@dataclass(frozen=True)
class VehicleParameters:
    """
    Parameters of the tricycle model of a front-steered vehicle.

    The reference point is the centre of the rear axle; the centre of mass is half a
    wheelbase ahead of it. All values are SI.
    """

    mass: float = field(default=75.0, metadata=described(
        'Vehicle mass m [kg] (seed Table 5-1).', 1e-3, 1e5))
    wheelbase: float = field(default=1.0, metadata=described(
        'Wheelbase L, rear axle to front wheel [m] (seed Table 5-1).', 1e-3, 100.0))
    max_throttle_force: float = field(default=50.0, metadata=described(
        'Largest throttle or brake force |f| [N] (seed Table 5-1).', 1e-6, 1e6))
    max_speed: float = field(default=5.0, metadata=described(
        'Hard speed limit [m/s] (seed Table 5-1).', 1e-6, 100.0))
    friction_coefficient: float = field(default=0.2, metadata=described(
        'Dynamic friction k_d [1/s], viscous: f_friction = k_d m V (seed Table 5-1).',
        0.0, 100.0))
    max_steering_angle: float = field(default=math.radians(30.0), metadata=described(
        'Steering limit phi_max [rad], strictly below pi/2' + _NOT_IN_SEED, 1e-6, 1.5707))
    max_steering_rate: float = field(default=1.0, metadata=described(
        'Steering rate limit [rad/s]' + _NOT_IN_SEED, 1e-6, 100.0))
    body_width: float = field(default=0.6, metadata=described(
        'Body width W [m], for the default yaw inertia and the body clearance'
        + _NOT_IN_SEED, 0.0, 100.0))
    body_overhang: float = field(default=0.1, metadata=described(
        'How far the body reaches beyond each axle, behind the rear and ahead of the front '
        '[m]: the body is L + 2 overhang long, for the body clearance (cfc_core.body; not in '
        'the seed, whose "length" 1 m is the wheelbase)', 0.0, 100.0))
    yaw_inertia: float = field(default=0.0, metadata=described(
        'Yaw inertia Izz about the centre of mass [kg m^2]; 0 derives m (L^2 + W^2) / 12'
        + _NOT_IN_SEED, 0.0, 1e7))
    allow_reverse: bool = field(default=False, metadata=described(
        'Whether a negative throttle force may drive the vehicle backwards; if false, '
        'braking stops it at rest.'))

    def __post_init__(self):
        # Where the model is singular, said as such (its range's end, 1.5707, is below).
        checked_number(self.max_steering_angle, 'max_steering_angle')
        if self.max_steering_angle >= math.pi / 2:
            raise ValueError(
                f'max_steering_angle must be below pi/2 (90 deg), where the model is '
                f'singular, not {self.max_steering_angle!r} '
                f'({math.degrees(self.max_steering_angle):.1f} deg)')
        # The one range of each field, the one its ROS parameter descriptor carries: what
        # a node would refuse is refused here, before a run starts, by both engines.
        check_ranges(self)

    @cached_property  # read four times per integration step
    def izz(self):
        """Yaw inertia about the centre of mass [kg m^2]: given, or m (L^2 + W^2) / 12."""
        if self.yaw_inertia > 0.0:
            return self.yaw_inertia
        return self.mass * (self.wheelbase ** 2 + self.body_width ** 2) / 12.0

    @property
    def min_turning_radius(self):
        """Radius of the tightest turn of the rear-axle centre, L / tan(phi_max) [m]."""
        return self.wheelbase / math.tan(self.max_steering_angle)

    @property
    def terminal_speed(self):
        """Speed at which full throttle balances friction, f_max / (k_d m) [m/s]."""
        if self.friction_coefficient == 0.0:
            return math.inf
        return self.max_throttle_force / (self.friction_coefficient * self.mass)

    def as_dict(self):
        """Return the parameters as a plain dict, in field order."""
        return asdict(self)

    @classmethod
    def from_mapping(cls, values):
        """
        Build from a mapping of field names to values; unknown keys are refused.

        Raises
        ------
        ValueError
            On an unknown key (naming it and the known ones) or an invalid value.

        """
        known = {spec.name for spec in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f'unknown vehicle parameter {unknown[0]!r} '
                             f'(known: {", ".join(sorted(known))})')
        converted = {}
        for spec in fields(cls):
            if spec.name in values:
                value = values[spec.name]
                # YAML writes 75 for 75.0; accept integers for float fields.
                if spec.type in (float, 'float') and isinstance(value, int) \
                        and not isinstance(value, bool):
                    value = float(value)
                converted[spec.name] = value
        return cls(**converted)


def load_vehicle_parameters(path, node_name=None):
    """
    Read vehicle parameters from a ROS 2 parameter file.

    The file is the one a node takes with ``--params-file``: a block
    ``<node or /**>: ros__parameters: {...}``. The block of ``node_name`` (e.g.
    ``/f1/vehicle_sim``) wins over ``/**``. Keys of the node itself (`NODE_PARAMETERS`)
    are left to the node; any other unknown key is refused, so a typo never passes.

    Raises
    ------
    ValueError
        One line naming the file, on a missing or malformed file or a bad value.

    """
    document = load_yaml(path)
    if not isinstance(document, dict):
        raise ValueError(f'{path}: expected a mapping of node names to ros__parameters')
    values = {}
    for key in ('/**', node_name):
        block = document.get(key) if key else None
        if block is None:
            continue
        if not isinstance(block, dict) or not isinstance(block.get('ros__parameters'), dict):
            raise ValueError(f'{path}: {key}: expected a ros__parameters mapping')
        values.update(block['ros__parameters'])
    try:
        return VehicleParameters.from_mapping(
            {key: value for key, value in values.items() if key not in NODE_PARAMETERS})
    except ValueError as error:
        raise ValueError(f'{path}: {error}') from None
