"""Noise qualification: repeat one pose k times and estimate the measurement noise.

Before calibrating, the measuring chain is qualified (as industrial calibration tools
qualify their sensors): one pose of a measuring plane is measured ``repeats`` times
(default 10) with the table approaching the mark alternately moving up (+, even
repeats) and down (-, odd repeats) on both axes, and the legs touching off from below
every time (as in a campaign). From the recorded leg inputs s_j (3) and table readings
t_j (2), grouped by approach direction d:

- *alignment noise* σ_xy per table axis: the pooled standard deviation of t_j about its
  group mean (both axes pooled; dof 2 (k - 2)). It holds the operator's alignment
  error and every actuator error that moves the focus sideways;
- *probe repeatability* σ_z: the spread of the touch-off height, Δz_j = g · (s_j - s̄_d)
  with g = ∂F_z/∂s of the nominal model at the pose (dof k - 2). It holds the probe's
  trigger scatter and the legs' repeatability: the z noise of a record;
- *reversal error* per table axis: mean(t | +) - mean(t | -) with a Student-t interval
  (pooled variance, dof k - 2). The legs always touch off from below, so their reversal
  error is a constant offset the parameters dl_i absorb; it is not observable here.

Each estimate comes with a two-sided confidence interval (``confidence``, default 95 %;
chi-square for standard deviations, t for the reversal error; scipy.stats). A constant
probe pre-travel shifts every repeat alike and cannot be seen by repetition.

The identification uses the result for its weights: a campaign approaches the table from
both sides, so its x, y noise is σ_c = sqrt(σ_xy² + (b_x² + b_y²) / 8) and the z weight is
σ_c / max(σ_z, :data:`Z_NOISE_FLOOR`) (instead of the assumed 10).
"""
from dataclasses import dataclass
import hashlib
import json
import math
import numbers

import numpy as np
from scipy import stats

from rps_calib.calibration.campaign import procedure
from rps_calib.calibration.identification.types import IdentificationOptions
from rps_calib.calibration.campaign.imperfections import ActuatorState, Imperfections
from rps_calib.calibration.campaign.noise import NoiseModel, SCALE_MAX
from rps_calib.calibration.campaign.simulation import touch_off_home
from rps_calib.model.bounds import clip_text, LENGTH_MAX
from rps_calib.model.geometry import Geometry, MachineLimits
from rps_calib.model.jacobians import focus_jacobians
from rps_calib.model.kinematics import axis_from_tilt_azimuth, inverse
from rps_calib.model.parameters import ParameterSet
from rps_calib.model.table import model_table

#: Default qualification pose: plane (mm), tilt and azimuth (deg).
DEFAULT_POSE = (1015.0, 10.0, 30.0)
#: Default number of repeats.
DEFAULT_REPEATS = 10
#: Smallest z noise used for a weight, mm: the touch-off's bisection resolution (2 µm);
#: below it the z residuals are trusted no further.
Z_NOISE_FLOOR = 0.002
#: Largest magnitude of an end of a confidence interval read from a file, mm (ten times
#: the largest noise scale: the intervals of a short run are wide).
CI_MAX = 10.0 * SCALE_MAX


@dataclass(frozen=True)
class QualificationData:
    """The records of a qualification run (mm, deg).

    Attributes
    ----------
    plane_z, tilt_deg, azimuth_deg : float
        The pose repeated.
    directions : ndarray (k,)
        Approach direction of the table per repeat (+1: moving up, -1: down).
    legs : ndarray (k, 3)
        Recorded leg inputs at the touch-off, mm.
    table_xy : ndarray (k, 2)
        Recorded table offsets from the plane's origin, mm.
    source : str
        Where the data come from (e.g. ``simulation machine.yaml seed 3``).
    """

    plane_z: float
    tilt_deg: float
    azimuth_deg: float
    directions: np.ndarray
    legs: np.ndarray
    table_xy: np.ndarray
    source: str = ''

    def __post_init__(self):
        k = len(self.directions)
        if k < 4:
            raise ValueError(f'qualification repeats: {k}, at least 4 are needed')
        if np.asarray(self.legs).shape != (k, 3) or np.asarray(self.table_xy).shape != (k, 2):
            raise ValueError(f'qualification: legs {np.shape(self.legs)} and table_xy '
                             f'{np.shape(self.table_xy)} must be ({k}, 3) and ({k}, 2)')
        d = np.asarray(self.directions)
        if not np.isin(d, (-1, 1)).all() or min((d > 0).sum(), (d < 0).sum()) < 2:
            raise ValueError('qualification directions: +1 / -1 with at least 2 repeats '
                             'of each')

    def digest(self):
        """Short id of the data (12 hex digits of a sha256): names the qualification."""
        raw = np.concatenate([np.ravel(self.directions), np.ravel(self.legs),
                              np.ravel(self.table_xy),
                              [self.plane_z, self.tilt_deg, self.azimuth_deg]])
        return hashlib.sha256(np.asarray(raw, dtype=float).tobytes()).hexdigest()[:12]


def simulate_qualification(truth, pose=DEFAULT_POSE, repeats=DEFAULT_REPEATS,
                           noise=NoiseModel(), imperfections=Imperfections(), rng=None,
                           geometry=Geometry(), limits=MachineLimits(), source=''):
    """Run the qualification procedure (module docstring) on a simulated machine.

    Parameters
    ----------
    truth : ParameterSet
        True parameters.
    pose : (float, float, float)
        Plane height (mm), tilt and azimuth (deg).
    repeats : int
        Number of repeats k (>= 4), alternating the table's approach direction.
    noise : NoiseModel
        Operator's table-alignment error per axis.
    imperfections : Imperfections
    rng : numpy.random.Generator, optional

    Returns
    -------
    QualificationData
    """
    rng = np.random.default_rng() if rng is None else rng
    plane, tilt, azimuth = (float(v) for v in pose)
    if int(repeats) < 4:
        raise ValueError(f'repeats: {repeats}, at least 4 are needed')
    state = ActuatorState(imperfections, rng, np.zeros(3), np.zeros(2))
    state.set_directions([1.0, 1.0, 1.0, 0.0, 0.0])
    s_home, home_focus = touch_off_home(truth, plane + state.trigger, state, geometry)
    mark = home_focus[:2] - state.actual(s_home, np.zeros(2))[1]
    axis = axis_from_tilt_azimuth(math.radians(tilt), math.radians(azimuth))
    directions = np.where(np.arange(int(repeats)) % 2 == 0, 1.0, -1.0)
    legs, table = [], []
    for d in directions:
        state.set_directions([1.0, 1.0, 1.0, d, d])
        ik = inverse(truth, plane + state.trigger, axis, geometry=geometry, limits=limits)
        if not ik.ok[0]:
            raise ValueError(f'qualification pose {pose}: {ik.messages[0]}')
        actual_table = ik.focus[0, :2] - mark + noise.sample(rng, 2)
        command_legs, command_table = state.commanded_for(ik.legs[0], actual_table)
        legs.append(command_legs)
        table.append(command_table)
    return QualificationData(plane, tilt, azimuth, directions, np.array(legs),
                             np.array(table), source=source)


def run_qualification(machine, params, pose=DEFAULT_POSE, repeats=DEFAULT_REPEATS,
                      geometry=Geometry(), limits=MachineLimits(),
                      settings=procedure.ProbeSettings(), check_cancel=lambda: None,
                      progress=None, source=''):
    """Run the qualification procedure (module docstring) on a machine.

    ``machine``: :class:`procedure.MachineInterface` (the controller's, over DDS). A home
    on the pose's plane (touch-off, the operator marks the origin), then per repeat j
    with direction d_j (+1, -1, ...): the table to :data:`procedure.PRE_POSITION` on the
    d_j side below where the active model ``params`` puts the mark under the ball, a touch-off
    along the pose's IK path from below during which the table approaches that target
    moving d_j, and the operator's alignment. The records are the latched legs and the
    aligned table offset from the home mark (mm). The operator's alignment jogs the table
    last, so on a machine the table's final direction is the jog's, not d_j: the reversal
    error estimated here is the operator's table reversal (about 0 for a jog direction
    independent of d_j) and table backlash shows in the alignment noise instead; the
    offline :func:`simulate_qualification` lands the table from d_j exactly.

    Parameters
    ----------
    pose : (float, float, float)
        Plane height (mm), tilt and azimuth (deg).
    repeats : int
        k >= 4.
    settings : procedure.ProbeSettings
    check_cancel : callable
        Raises :class:`procedure.Canceled` to stop.
    progress : callable(repeat_index, repeats, text), optional

    Returns
    -------
    QualificationData
        Raises :class:`procedure.StepFailed`, :class:`procedure.Canceled` or
        :class:`procedure.MachineGone` like the campaign's steps.
    """
    plane, tilt, azimuth = (float(v) for v in pose)
    repeats = int(repeats)
    if repeats < 4:
        raise ValueError(f'repeats: {repeats}, at least 4 are needed')
    progress = progress or (lambda i, n, text: None)
    progress(0, repeats, f'homing on plane {plane:g} mm')
    h = procedure.home(machine, params, plane, geometry, limits, settings, check_cancel)
    path = procedure.pose_path(params, plane, axis_from_tilt_azimuth(math.radians(tilt),
                                                                     math.radians(azimuth)),
                               geometry, limits, settings.waypoint_step)
    target = model_table(params, h.legs, h.table, path.legs_at(0.0), geometry)
    if (np.abs(target) > limits.table_travel - procedure.PRE_POSITION).any():
        raise procedure.StepFailed(f'qualification pose {pose}: the table would need '
                                   f'{target.round(3).tolist()} mm, beyond the travel '
                                   f'±{limits.table_travel:g} mm less the pre-position')
    directions = np.where(np.arange(repeats) % 2 == 0, 1.0, -1.0)
    legs, table = [], []
    start = h.offset
    for j, d in enumerate(directions):
        check_cancel()
        progress(j, repeats, f'repeat {j + 1}/{repeats} (table approaching '
                             f'{"up" if d > 0 else "down"})')
        machine.move(table=target - d * procedure.PRE_POSITION)
        touch = procedure.touch_off(machine, path, start, settings, check_cancel, target)
        aligned = np.asarray(machine.align(plane, j, repeats, False), float)
        start = touch.d
        legs.append(touch.legs)
        table.append(aligned - np.asarray(h.table, float))
    return QualificationData(plane, tilt, azimuth, directions, np.array(legs),
                             np.array(table), source=source)


@dataclass(frozen=True)
class Qualification:
    """Qualified measurement noise with confidence intervals (mm); see :func:`qualify`.

    Attributes
    ----------
    id : str
        :meth:`QualificationData.digest` of the data.
    repeats : int
    confidence : float
    alignment_noise, probe_repeatability : float
        σ_xy per table axis and σ_z, mm.
    alignment_ci, probe_ci : (float, float)
        Their confidence intervals, mm.
    reversal : (float, float)
        Table reversal error x, y, mm.
    reversal_ci : ((float, float), (float, float))
    dof_xy, dof_z : int
        Degrees of freedom of σ_xy and σ_z.
    pose : (float, float, float)
    source : str
    """

    id: str
    repeats: int
    confidence: float
    alignment_noise: float
    alignment_ci: tuple
    probe_repeatability: float
    probe_ci: tuple
    reversal: tuple
    reversal_ci: tuple
    dof_xy: int
    dof_z: int
    pose: tuple
    source: str = ''

    def __post_init__(self):
        _check_text('id', self.id, 64)
        _check_text('source', self.source, 500)
        _check_int('repeats', self.repeats, 4, 10_000)
        _check_int('dof_z', self.dof_z, self.repeats - 2, self.repeats - 2)
        _check_int('dof_xy', self.dof_xy, 2 * self.dof_z, 2 * self.dof_z)
        _check_number('confidence', self.confidence, 0.0, 1.0, open_ends=True)
        _check_number('alignment_noise_mm', self.alignment_noise, 0.0, SCALE_MAX,
                      open_ends=True)
        _check_number('probe_repeatability_mm', self.probe_repeatability, 0.0, SCALE_MAX)
        _check_interval('alignment_ci_mm', self.alignment_ci, 0.0, CI_MAX)
        _check_interval('probe_ci_mm', self.probe_ci, 0.0, CI_MAX)
        _check_vector('reversal_mm', self.reversal, 2, CI_MAX)
        if not isinstance(self.reversal_ci, tuple) or len(self.reversal_ci) != 2:
            raise ValueError(f'qualification reversal_ci_mm: {self.reversal_ci!r}, expected '
                             'two intervals (x, y)')
        for axis, interval in zip('xy', self.reversal_ci):
            _check_interval(f'reversal_ci_mm.{axis}', interval, -CI_MAX, CI_MAX)
        _check_vector('pose', self.pose, 3, LENGTH_MAX)

    @property
    def campaign_noise(self):
        """x, y noise of a campaign's records, mm: σ_xy with the reversal error's share."""
        return math.sqrt(self.alignment_noise ** 2 + sum(b * b for b in self.reversal) / 8.0)

    @property
    def z_noise(self):
        """z noise of a record used for the weights, mm (at least :data:`Z_NOISE_FLOOR`)."""
        return max(self.probe_repeatability, Z_NOISE_FLOOR)

    @property
    def z_weight(self):
        """Weight of the F_z residuals against x, y for the identification."""
        return self.campaign_noise / self.z_noise

    def to_dict(self):
        """JSON-able dict (mm); :meth:`from_dict` reads it back."""
        return {'id': self.id, 'repeats': self.repeats, 'confidence': self.confidence,
                'alignment_noise_mm': self.alignment_noise,
                'alignment_ci_mm': list(self.alignment_ci),
                'probe_repeatability_mm': self.probe_repeatability,
                'probe_ci_mm': list(self.probe_ci),
                'reversal_mm': list(self.reversal),
                'reversal_ci_mm': [list(c) for c in self.reversal_ci],
                'dof_xy': self.dof_xy, 'dof_z': self.dof_z,
                'pose': {'plane_z': self.pose[0], 'tilt_deg': self.pose[1],
                         'azimuth_deg': self.pose[2]},
                'campaign_noise_mm': self.campaign_noise, 'z_noise_mm': self.z_noise,
                'z_weight': self.z_weight, 'source': self.source,
                'not_observable': 'probe pre-travel (a constant depth) and the legs\' '
                                  'reversal error (every touch-off approaches from below)'}

    @classmethod
    def from_dict(cls, data):
        """Read :meth:`to_dict`'s mapping; ValueError names the missing or bad key.

        The values it derives (``campaign_noise_mm``, ``z_noise_mm``, ``z_weight``) are
        computed again; where the mapping holds them they must agree, so an edited weight
        is refused rather than silently replaced.
        """
        if not isinstance(data, dict):
            raise ValueError(f'qualification: expected a mapping, got {type(data).__name__}')
        try:
            pose = data['pose']
            result = cls(id=data['id'], repeats=data['repeats'],
                         confidence=data['confidence'],
                         alignment_noise=data['alignment_noise_mm'],
                         alignment_ci=tuple(data['alignment_ci_mm']),
                         probe_repeatability=data['probe_repeatability_mm'],
                         probe_ci=tuple(data['probe_ci_mm']),
                         reversal=tuple(data['reversal_mm']),
                         reversal_ci=tuple(tuple(c) for c in data['reversal_ci_mm']),
                         dof_xy=data['dof_xy'], dof_z=data['dof_z'],
                         pose=(pose['plane_z'], pose['tilt_deg'], pose['azimuth_deg']),
                         source=data.get('source', ''))
        except (KeyError, TypeError) as exc:
            raise ValueError(f'qualification: missing or malformed key {exc}') from None
        except ValueError as exc:
            if str(exc).startswith('qualification'):
                raise
            raise ValueError(f'qualification: {exc}') from None
        for key, value in (('campaign_noise_mm', result.campaign_noise),
                           ('z_noise_mm', result.z_noise), ('z_weight', result.z_weight)):
            if key in data and not _agrees(data[key], value):
                raise ValueError(f'qualification {key}: {data[key]!r} does not agree with '
                                 f'the values it is derived from ({value:.6g})')
        return result

    @classmethod
    def from_json(cls, path):
        """Read a qualification written by ``rps-calib qualify`` (JSON)."""
        with open(path, encoding='utf-8') as stream:
            try:
                data = json.load(stream)
            except json.JSONDecodeError as exc:
                raise ValueError(f'qualification {path}: not valid JSON: {exc}') from None
        records = data.get('records') if isinstance(data, dict) else None
        if isinstance(data, dict):
            data = data.get('qualification', data)
        try:
            result = cls.from_dict(data)
            if records is not None:
                _check_records(result, records)
        except ValueError as exc:
            raise ValueError(f'qualification file {path}: {exc}') from None
        return result


def _check_records(result, records):
    """The records beside a qualification (``rps-calib qualify``) must be the ones it names."""
    try:
        data = QualificationData(*result.pose, np.asarray(records['directions'], float),
                                 np.asarray(records['legs'], float),
                                 np.asarray(records['table_xy'], float))
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f'qualification records: missing or malformed ({exc})') from None
    if data.digest() != result.id:
        raise ValueError(f'qualification id {result.id!r} is not the digest of its records '
                         f'({data.digest()!r}): the file was edited')


def _agrees(stored, value):
    """Whether a stored derived value equals the recomputed one (to 1e-9 relative)."""
    return (isinstance(stored, numbers.Real) and not isinstance(stored, bool)
            and math.isclose(float(stored), value, rel_tol=1e-9, abs_tol=1e-12))


def _check_text(field, value, length):
    if not isinstance(value, str) or len(value) > length:
        raise ValueError(f'qualification {field}: expected a text of at most {length} '
                         f'characters, got {clip_text(repr(value), 40)}')


def _check_int(field, value, low, high):
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) \
            or not low <= value <= high:
        limit = f'{low}' if low == high else f'in [{low}, {high}]'
        raise ValueError(f'qualification {field}: {clip_text(repr(value), 40)}, expected '
                         f'an integer {limit}')


def _check_number(field, value, low, high, open_ends=False):
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool) \
        and math.isfinite(value)
    if ok:
        ok = low < value < high if open_ends else low <= value <= high
    if not ok:
        left, right = ('(', ')') if open_ends else ('[', ']')
        raise ValueError(f'qualification {field}: {clip_text(repr(value), 40)}, expected a '
                         f'finite number in {left}{low:g}, {high:g}{right}')


def _check_vector(field, values, size, bound):
    if not isinstance(values, tuple) or len(values) != size:
        raise ValueError(f'qualification {field}: {clip_text(repr(values), 60)}, expected '
                         f'{size} numbers')
    for i, value in enumerate(values):
        _check_number(f'{field}[{i}]', value, -bound, bound)


def _check_interval(field, values, low, high):
    _check_vector(field, values, 2, max(abs(low), abs(high)))
    for i, value in enumerate(values):
        _check_number(f'{field}[{i}]', value, low, high)
    if values[0] > values[1]:
        raise ValueError(f'qualification {field}: {list(values)}, the lower end is above '
                         'the upper')


def _sigma_ci(sum_squares, dof, confidence):
    """Standard deviation and its chi-square confidence interval, mm."""
    alpha = 1.0 - confidence
    sigma = math.sqrt(sum_squares / dof)
    low = math.sqrt(sum_squares / stats.chi2.ppf(1.0 - alpha / 2.0, dof))
    high = math.sqrt(sum_squares / stats.chi2.ppf(alpha / 2.0, dof))
    return sigma, (low, high)


def qualify(data, confidence=0.95, geometry=Geometry()):
    """Estimate the measurement noise from a qualification run (module docstring).

    Parameters
    ----------
    data : QualificationData
    confidence : float
        Level of the two-sided intervals, in (0, 1).

    Returns
    -------
    Qualification
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f'confidence: {confidence}, must be in (0, 1)')
    d = np.asarray(data.directions)
    legs, table = np.asarray(data.legs, float), np.asarray(data.table_xy, float)
    groups = [d > 0, d < 0]
    dev_t = np.vstack([table[g] - table[g].mean(axis=0) for g in groups])
    dev_s = np.vstack([legs[g] - legs[g].mean(axis=0) for g in groups])
    _, d_legs, _ = focus_jacobians(ParameterSet.nominal(), legs.mean(axis=0)[None, :],
                                   geometry=geometry)
    dz = dev_s @ np.asarray(d_legs)[0, 2]
    dof = d.size - 2
    sigma_xy, ci_xy = _sigma_ci(float(np.sum(dev_t ** 2)), 2 * dof, confidence)
    sigma_z, ci_z = _sigma_ci(float(np.sum(dz ** 2)), dof, confidence)
    t = stats.t.ppf(0.5 + confidence / 2.0, dof)
    spread = math.sqrt(1.0 / groups[0].sum() + 1.0 / groups[1].sum())
    reversal, reversal_ci = [], []
    for axis in range(2):
        diff = float(table[groups[0], axis].mean() - table[groups[1], axis].mean())
        half = t * math.sqrt(np.sum(dev_t[:, axis] ** 2) / dof) * spread
        reversal.append(diff)
        reversal_ci.append((diff - half, diff + half))
    return Qualification(
        id=data.digest(), repeats=int(d.size), confidence=float(confidence),
        alignment_noise=sigma_xy, alignment_ci=ci_xy, probe_repeatability=sigma_z,
        probe_ci=ci_z, reversal=tuple(reversal), reversal_ci=tuple(reversal_ci),
        dof_xy=2 * dof, dof_z=dof, pose=(data.plane_z, data.tilt_deg, data.azimuth_deg),
        source=data.source)


def identification_options(qualification, **options):
    """:class:`IdentificationOptions` weighted by ``qualification`` and recording it.

    ``z_weight`` is :attr:`Qualification.z_weight`; other keyword arguments pass through.
    """
    return IdentificationOptions(z_weight=qualification.z_weight,
                                 qualification=qualification.to_dict(), **options)
