"""Machine files: the simulated "true" machine the driver node plays.

A machine file is a YAML mapping (mm, degrees, seconds)::

    # every key is optional; missing keys take the defaults shown
    parameters:              # true error parameters (docs/model.md names, mm / deg; missing = 0)
      d1x: 1.2
      a1: 0.03
    random:                  # instead of `parameters`: draw them uniformly in
      seed: 7                #   ±scale x docs/model.md tolerances from this seed
      scale: 1.0
    geometry: {base_radius: 200.0, platform_radius: 140.0, focus_offset: 244.0,
               measuring_plane: 1015.0, highest_plane: 1215.0}
    limits: {stroke_min: 730.0, stroke_max: 1040.0, table_travel: 150.0, tilt_max_deg: 21.0}
    speeds: {leg: 10.0, table: 25.0}        # actuator speeds, mm/s (at time scale 1)
    planes:                  # the measuring planes mounted: nominal height -> true height
      - {nominal: 1015.0, true: 1015.0}     #   (mm, base frame z); the gauge-block plane
      - {nominal: 1215.0, true: 1215.0}     #   is the second one
    operator_noise: gauss:0.2               # table-alignment error (calibration.campaign.noise)
    noise_seed: 0                           # seed of the operator's errors
    probe: {contact_tolerance: 0.005, travel: 10.0}   # mm
    initial: {legs: [750.0, 750.0, 750.0], table: [0.0, 0.0]}   # mm
    imperfections:           # outside the 21-parameter model (calibration.campaign.imperfections)
      repeatability: {legs: 0.0, table: 0.0}   # σ per axis, mm (one number or 3 / 2)
      backlash: {legs: 0.0, table: 0.0}        # reversal error per axis, mm
      leg_scale_ppm: 0.0                       # leg scale error, ppm (one number or 3)
      probe: {repeatability: 0.0, pretravel: 0.0}   # trigger σ and pre-travel, mm

The probe reports contact when the true focus is within ``contact_tolerance`` below a
plane or pressed into it by at most ``travel`` (the ball-end probe's spring travel):
``true - contact_tolerance <= F_z <= true + travel``; with a probe pre-travel or trigger
repeatability the lower end is ``true + trigger - contact_tolerance`` (the trigger depth
drawn for the approach). All imperfections default to 0: the exact machine.

Examples
--------
>>> m = random_machine(7)
>>> m.source
'random:7'
>>> m.plane_height(1015.0)
1015.0
"""
import dataclasses
import math
import numbers

import numpy as np
import yaml

from rps_calib.model.bounds import check_magnitude, clip_text, LENGTH_MAX
from rps_calib.model.geometry import Geometry, MachineLimits
from rps_calib.calibration.campaign.imperfections import checked_mapping, Imperfections
from rps_calib.calibration.campaign.machine_sim import (CONTACT_TOLERANCE, PROBE_TRAVEL,
                                                        START_LEGS)
from rps_calib.calibration.campaign.noise import NoiseModel
from rps_calib.model.parameters import load_yaml, ParameterSet

_TOP_KEYS = ('parameters', 'random', 'geometry', 'limits', 'speeds', 'planes',
             'operator_noise', 'noise_seed', 'probe', 'initial', 'imperfections')

#: Default actuator speeds, mm/s: legs and table axes.
DEFAULT_LEG_SPEED = 10.0
DEFAULT_TABLE_SPEED = 25.0
#: Default probe contact tolerance and spring travel, mm, and leg inputs at start-up, mm
#: (below every measuring plane): the simulated campaigns' (machine_sim).
DEFAULT_CONTACT_TOLERANCE = CONTACT_TOLERANCE
DEFAULT_PROBE_TRAVEL = PROBE_TRAVEL
DEFAULT_INITIAL_LEGS = START_LEGS
#: Default operator noise (the paper's best case: 0.2 mm).
DEFAULT_NOISE = 'gauss:0.2'


def _number(where, value, positive=False):
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f'{where}: expected a number, got {clip_text(repr(value), 60)}')
    check_magnitude(where, value, LENGTH_MAX, '')
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f'{where}: expected a finite number, got {value!r}')
    if positive and value <= 0.0:
        raise ValueError(f'{where}: must be > 0, got {value!r}')
    return value


@dataclasses.dataclass(frozen=True, eq=False)
class Machine:
    """A simulated machine: true parameters, envelope, actuators, probe and operator.

    Attributes
    ----------
    parameters : ParameterSet
        True error parameters (vector units mm, rad).
    geometry : Geometry
    limits : MachineLimits
    leg_speed, table_speed : float
        Actuator speeds, mm/s at time scale 1.
    planes : tuple of (float, float)
        ``(nominal, true)`` heights of the mounted measuring planes, mm.
    operator_noise : NoiseModel
        The simulated operator's table-alignment error per axis.
    noise_seed : int
        Seed of the operator's error draws.
    contact_tolerance, probe_travel : float
        Probe contact band below / into a plane, mm.
    initial_legs : tuple of 3 float
        Leg inputs at start-up, mm.
    initial_table : tuple of 2 float
        Table position at start-up, mm.
    imperfections : Imperfections
        Actuator and probe imperfections outside the model (default none).
    source : str
        Where the machine came from (file path or ``random:SEED``).
    """

    parameters: ParameterSet
    geometry: Geometry = Geometry()
    limits: MachineLimits = MachineLimits()
    leg_speed: float = DEFAULT_LEG_SPEED
    table_speed: float = DEFAULT_TABLE_SPEED
    planes: tuple = ((1015.0, 1015.0), (1215.0, 1215.0))
    operator_noise: NoiseModel = NoiseModel.parse(DEFAULT_NOISE)
    noise_seed: int = 0
    contact_tolerance: float = DEFAULT_CONTACT_TOLERANCE
    probe_travel: float = DEFAULT_PROBE_TRAVEL
    initial_legs: tuple = DEFAULT_INITIAL_LEGS
    initial_table: tuple = (0.0, 0.0)
    imperfections: Imperfections = Imperfections()
    source: str = ''

    def __post_init__(self):
        for name in ('leg_speed', 'table_speed', 'contact_tolerance', 'probe_travel'):
            _number(f'machine {name}', getattr(self, name), positive=True)
        if self.probe_travel <= self.contact_tolerance:
            raise ValueError(f'machine probe travel {self.probe_travel} mm must exceed the '
                             f'contact tolerance {self.contact_tolerance} mm')
        if not self.planes:
            raise ValueError('machine planes: at least one measuring plane is needed')
        nominal = [p[0] for p in self.planes]
        if len(set(nominal)) != len(nominal):
            raise ValueError(f'machine planes: nominal heights {nominal} must be distinct')
        trues = sorted(p[1] for p in self.planes)
        gap = self.probe_travel + self.contact_tolerance
        for low, high in zip(trues, trues[1:]):
            if high - low <= gap:
                raise ValueError(f'machine planes: true heights {low} and {high} mm are closer '
                                 f'than the probe band ({gap} mm)')
        legs = np.asarray(self.initial_legs, dtype=float)
        if legs.shape != (3,) or ((legs < self.limits.stroke_min)
                                  | (legs > self.limits.stroke_max)).any():
            raise ValueError(f'machine initial legs {legs.tolist()} mm: expected 3 values in '
                             f'[{self.limits.stroke_min}, {self.limits.stroke_max}] mm')
        table = np.asarray(self.initial_table, dtype=float)
        if table.shape != (2,) or (np.abs(table) > self.limits.table_travel).any():
            raise ValueError(f'machine initial table {table.tolist()} mm: expected 2 values '
                             f'within ±{self.limits.table_travel} mm')

    def plane_height(self, nominal, tol=1e-6):
        """True height (mm) of the mounted plane whose nominal height is ``nominal`` (mm).

        Raises
        ------
        KeyError
            No such plane is mounted.
        """
        for nom, true in self.planes:
            if abs(nom - nominal) <= tol:
                return true
        raise KeyError(f'no measuring plane with nominal height {nominal} mm is mounted '
                       f'(planes: {[p[0] for p in self.planes]})')

    def contact(self, focus_z, trigger=0.0):
        """True when a focus at height ``focus_z`` (mm) touches a plane (see module doc).

        ``trigger``: the probe's trigger depth of this approach, mm
        (:attr:`rps_calib.calibration.campaign.imperfections.ActuatorState.trigger`).
        """
        return any(true + trigger - self.contact_tolerance <= focus_z
                   <= true + self.probe_travel for _, true in self.planes)

    def to_dict(self):
        """The machine as a machine-file mapping (mm, deg); :func:`machine_from_dict` reads it.

        ``imperfections`` is written only when there are any.
        """
        out = {
            'parameters': self.parameters.to_dict(),
            'geometry': self.geometry.to_dict(),
            'limits': self.limits.to_dict(),
            'speeds': {'leg': self.leg_speed, 'table': self.table_speed},
            'planes': [{'nominal': n, 'true': t} for n, t in self.planes],
            'operator_noise': str(self.operator_noise),
            'noise_seed': self.noise_seed,
            'probe': {'contact_tolerance': self.contact_tolerance,
                      'travel': self.probe_travel},
            'initial': {'legs': list(self.initial_legs), 'table': list(self.initial_table)},
        }
        if not self.imperfections.is_zero:
            out['imperfections'] = self.imperfections.to_dict()
        return out

    def to_yaml(self, path, header=''):
        """Write the machine file (optional ``#`` comment ``header`` first)."""
        lines = ''.join(f'# {line}\n' for line in header.splitlines())
        for key, value in self.to_dict().items():
            block = key in ('parameters', 'planes') or not isinstance(value, dict)
            lines += yaml.safe_dump({key: value}, sort_keys=False, width=99,
                                    default_flow_style=False if block else None)
        with open(path, 'w', encoding='utf-8') as stream:
            stream.write(lines)


def random_machine(seed, scale=1.0, **overrides):
    """A machine with parameters uniform in ±``scale`` x docs/model.md tolerances from ``seed``.

    ``overrides`` set other :class:`Machine` fields; ``noise_seed`` defaults to ``seed``.
    """
    rng = np.random.default_rng(int(seed))
    fields = {'noise_seed': int(seed), 'source': f'random:{int(seed)}'}
    fields.update(overrides)
    return Machine(parameters=ParameterSet.random(rng, scale), **fields)


def machine_from_dict(data, source=''):
    """Build a :class:`Machine` from a machine-file mapping; ValueError names the key."""
    data = checked_mapping('machine file', data, _TOP_KEYS)
    fields = {'source': source}
    if 'parameters' in data and 'random' in data:
        raise ValueError('machine file: give either parameters or random, not both')
    if 'random' in data:
        rnd = checked_mapping('random', data['random'], ('seed', 'scale'))
        if 'seed' not in rnd:
            raise ValueError('random: seed is required')
        seed = rnd['seed']
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f'random.seed: expected an integer >= 0, got {seed!r}')
        scale = _number('random.scale', rnd.get('scale', 1.0), positive=True)
        rng = np.random.default_rng(seed)
        fields['parameters'] = ParameterSet.random(rng, scale)
        fields['noise_seed'] = seed
    else:
        fields['parameters'] = ParameterSet.from_dict(data.get('parameters') or {})
    if 'geometry' in data:
        fields['geometry'] = Geometry.from_dict(checked_mapping('geometry', data['geometry'], (
            f.name for f in dataclasses.fields(Geometry))))
    if 'limits' in data:
        fields['limits'] = MachineLimits.from_dict(data['limits'] or {})
    speeds = checked_mapping('speeds', data.get('speeds'), ('leg', 'table'))
    if 'leg' in speeds:
        fields['leg_speed'] = _number('speeds.leg', speeds['leg'], positive=True)
    if 'table' in speeds:
        fields['table_speed'] = _number('speeds.table', speeds['table'], positive=True)
    if 'planes' in data:
        planes = data['planes']
        if not isinstance(planes, list):
            raise ValueError('planes: expected a list of {nominal, true} mappings')
        parsed = []
        for i, plane in enumerate(planes):
            plane = checked_mapping(f'planes[{i}]', plane, ('nominal', 'true'))
            if 'nominal' not in plane:
                raise ValueError(f'planes[{i}]: nominal is required')
            nominal = _number(f'planes[{i}].nominal', plane['nominal'], positive=True)
            true = _number(f'planes[{i}].true', plane.get('true', nominal), positive=True)
            parsed.append((nominal, true))
        fields['planes'] = tuple(parsed)
    if 'operator_noise' in data:
        try:
            fields['operator_noise'] = NoiseModel.parse(data['operator_noise'])
        except ValueError as exc:
            raise ValueError(f'operator_noise: {exc}') from None
    if 'noise_seed' in data:
        seed = data['noise_seed']
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f'noise_seed: expected an integer >= 0, got {seed!r}')
        fields['noise_seed'] = seed
    probe = checked_mapping('probe', data.get('probe'), ('contact_tolerance', 'travel'))
    if 'contact_tolerance' in probe:
        fields['contact_tolerance'] = _number('probe.contact_tolerance',
                                              probe['contact_tolerance'], positive=True)
    if 'travel' in probe:
        fields['probe_travel'] = _number('probe.travel', probe['travel'], positive=True)
    initial = checked_mapping('initial', data.get('initial'), ('legs', 'table'))
    for key, count in (('legs', 3), ('table', 2)):
        if key in initial:
            value = initial[key]
            if not isinstance(value, list) or len(value) != count:
                raise ValueError(f'initial.{key}: expected a list of {count} numbers (mm)')
            fields[f'initial_{key}'] = tuple(
                _number(f'initial.{key}[{i}]', v) for i, v in enumerate(value))
    if 'imperfections' in data:
        fields['imperfections'] = Imperfections.from_dict(data['imperfections'])
    return Machine(**fields)


def load_machine_file(path):
    """Read a machine file (see the module docstring); ValueError names file and key."""
    with open(path, encoding='utf-8') as stream:
        try:
            data = load_yaml(stream)
        except yaml.YAMLError as exc:
            raise ValueError(f'machine file {path}: not valid YAML: {exc}') from None
    try:
        return machine_from_dict(data or {}, source=str(path))
    except ValueError as exc:
        raise ValueError(f'machine file {path}: {exc}') from None
