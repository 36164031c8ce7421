"""Identifiability analysis: which directions of the 21 parameters the records determine.

Unidentifiable directions are found numerically from the SVD of the
identification Jacobian with columns scaled by the tolerance bands (so mm
and rad compare; "scaled space" below):

1. *No residual sees them* (singular value below ``null_tolerance`` of the
   largest). Table offsets are differences of F_xy and F_z is blind to
   horizontal motion, so a rigid horizontal translation of the whole base
   (d1x = d2x = d3x, likewise y) changes nothing: two exact null directions
   for any data. Too few or degenerate poses add more.
2. *The records determine them worse than the tolerance band* (standard
   deviation sigma / s above ``std_limit`` bands, sigma the table-alignment
   noise). The strongest of these is, for each leg i, moving joint A_i
   along its leg while shortening the leg by the same amount (d_i along the
   leg, mostly d_iz, against dl_i): the tip circle changes only at second
   order in the leg-angle excursion (singular value ~1e-7 of the largest).
   With noise-free records nothing is dropped here and the fit is exact.

:func:`analyse` gives the covariance, the prior spread along the directions
not identified and their description for the result;
:func:`check_records` refuses records that cannot calibrate at all.
"""
from dataclasses import dataclass
import functools
import math

import numpy as np

from rps_calib.calibration.identification.types import CalibrationDataError, Identifiability
from rps_calib.calibration.campaign.measurements import MeasurementSet
from rps_calib.calibration.identification.residual_problem import ResidualProblem
from rps_calib.model.geometry import BASE_ANGLES
from rps_calib.model.kinematics import axis_from_tilt_azimuth, forward, home_legs, inverse
from rps_calib.model.parameters import (PARAM_INDEX, PARAM_NAMES, ParameterSet, TOLERANCES,
                                        to_file_units)

#: Legs within this distance (mm) on the same plane count as the same pose.
DUPLICATE_TOLERANCE = 1e-6


@dataclass(frozen=True)
class Linearisation:
    """The fit linearised at one point, in the coordinates of a basis of the scaled space.

    Attributes
    ----------
    residuals : (M,) weighted residuals, mm.
    u, s, vt : SVD of the tolerance-scaled Jacobian times the basis.
    rank : int, singular values above 1e-12 of the largest.
    n_xy : int, number of x and y residuals (they come first).
    """

    residuals: np.ndarray
    u: np.ndarray
    s: np.ndarray
    vt: np.ndarray
    rank: int
    n_xy: int

    @property
    def leverage(self):
        """(M,) leverage of every residual in the fit (diagonal of the hat matrix)."""
        return np.sum(self.u[:, :self.rank] ** 2, axis=1)


def linearise(problem, delta, basis):
    """:class:`Linearisation` of ``problem`` at ``delta`` in the span of ``basis``."""
    r, jac = problem.evaluate(delta)
    u, sv, vt = np.linalg.svd((jac * TOLERANCES[problem.free]) @ basis, full_matrices=False)
    rank = int(np.count_nonzero(sv > 1e-12 * sv[0])) if sv.size else 0
    return Linearisation(r, u, sv, vt, rank, 2 * problem.pose.size)


def noise_sigma(lin, options):
    """Table-alignment noise, mm: given, or from the x/y residuals and their dof."""
    if options.noise_std is not None:
        return float(options.noise_std)
    n_xy = lin.n_xy
    dof = n_xy - np.sum(lin.u[:n_xy, :lin.rank] ** 2)
    r = lin.residuals[:n_xy]
    return float(np.sqrt(np.sum(r ** 2) / dof)) if dof >= 1.0 else float('nan')


def seen_directions(problem, options):
    """Basis (free, r) of the scaled directions some residual sees, at the initial model."""
    _, s, vt = problem.scaled_svd(np.zeros(problem.free.size))
    return vt[s > options.null_tolerance * s[0]].T


def informative(problem, basis, sigma, options):
    """The directions of ``basis`` the data determine to ``std_limit`` tolerance bands.

    Uses the SVD at the initial model: a direction with scaled singular value s
    has standard deviation sigma / s tolerance bands.
    """
    if not math.isfinite(sigma):
        return basis
    _, s, vt = problem.scaled_svd(np.zeros(problem.free.size))
    with np.errstate(divide='ignore'):
        keep = (s > options.null_tolerance * s[0]) & (sigma / s <= options.std_limit)
    if np.count_nonzero(keep) >= basis.shape[1]:
        return basis
    return vt[keep].T


def analyse(problem, delta, basis, options, geometry):
    """:class:`Identifiability` of the fit at ``delta`` in the span of ``basis``."""
    free = problem.free
    scale = TOLERANCES[free]
    _, jac = problem.evaluate(delta)
    scaled = jac * scale
    s_all = np.linalg.svd(scaled, compute_uv=False)
    top = s_all[0] if s_all.size and s_all[0] > 0 else 1.0
    lin = linearise(problem, delta, basis)
    sb = lin.s
    sigma = noise_sigma(lin, options)
    directions = basis @ lin.vt.T
    inverse_s2 = np.divide(1.0, sb ** 2, out=np.zeros_like(sb), where=sb > 0)
    cov_scaled = (sigma ** 2) * (directions * inverse_s2) @ directions.T
    size = len(PARAM_NAMES)
    covariance = np.zeros((size, size))
    covariance[np.ix_(free, free)] = cov_scaled * np.outer(scale, scale)
    std = np.sqrt(np.clip(np.diag(covariance), 0.0, None))
    unidentifiable, prior = _unidentifiable(problem, basis, scaled, top, sigma, options,
                                            geometry)
    weakest = tuple(describe(directions[:, k], free, 'weakest identified',
                             singular_value=float(sb[k] / top),
                             std_bands=float(sigma / sb[k]) if sb[k] > 0 else None)
                    for k in range(sb.size - 1, max(sb.size - 4, -1), -1))
    return Identifiability(
        sigma=sigma, covariance=covariance, predictive_covariance=covariance + prior, std=std,
        rank=int(basis.shape[1]), singular_values=s_all / top,
        condition_number=float(sb[0] / sb[-1]) if sb.size and sb[-1] > 0 else float('inf'),
        unidentifiable=unidentifiable, weakest=weakest,
        correlations=correlations(covariance, free))


def _unidentifiable(problem, basis, scaled, top, sigma, options, geometry):
    """Descriptions of the directions outside ``basis`` and their prior covariance (21, 21).

    How well the records determine a direction v is judged where the choice was
    made, at the initial model: std(v) = sigma * |S^-1 V v| over the directions
    the records see at all.
    """
    free = problem.free
    size = len(PARAM_NAMES)
    _, s0, vt0 = problem.scaled_svd(np.zeros(free.size))
    seen = s0 > options.null_tolerance * s0[0]
    out, prior = [], np.zeros((size, size))
    for name, vector in align(complement(basis, free.size), known_directions(free, geometry)):
        coords = vt0 @ vector
        if np.linalg.norm(coords[seen]) < 1e-6:
            reason = 'no residual changes along it'
            spread, relative = None, float(np.linalg.norm(scaled @ vector) / top)
        else:
            inverse = float(np.linalg.norm(coords[seen] / s0[seen]))
            spread = sigma * inverse
            relative = float(1.0 / (inverse * s0[0]))
            reason = (f'the records determine it to +-{spread:.3g} tolerance bands '
                      f'(std_limit {options.std_limit:g})')
        out.append(describe(vector, free, name or 'combination', singular_value=relative,
                            std_bands=spread, reason=reason))
        full = np.zeros(size)
        full[free] = vector * TOLERANCES[free]
        prior += np.outer(full, full) / 3.0
    return tuple(out), prior


@functools.lru_cache(maxsize=8)
def _leg_directions(geometry):
    """Unit vectors e_i from joint A_i to tip a_i of the nominal machine at home, (3, 3)."""
    nominal = ParameterSet.nominal()
    fk = forward(nominal, home_legs(nominal, geometry.measuring_plane, geometry=geometry),
                 geometry=geometry)
    angles = np.array(BASE_ANGLES)
    joints = geometry.base_radius * np.column_stack([np.cos(angles), np.sin(angles),
                                                     np.zeros(3)])
    tips = np.asarray(fk.vertices)[0]
    return (tips - joints) / np.linalg.norm(tips - joints, axis=1)[:, None]


def known_directions(free, geometry):
    """Named motions the record model is (nearly) blind to, unit vectors of the scaled space.

    - ``base translation x|y|z``: every joint A_i moved alike (x, y: no residual
      changes at all; z: only the absolute F_z sees it).
    - ``leg i along itself``: joint A_i moved by t along its nominal leg direction
      and the leg offset dl_i by -t; the tip circle only changes at second
      order in the leg-angle excursion.
    """
    directions = {}
    for axis in range(3):
        v = np.zeros(len(PARAM_NAMES))
        v[[axis, 3 + axis, 6 + axis]] = 1.0
        directions[f'base translation {"xyz"[axis]}'] = v
    for i, e in enumerate(_leg_directions(geometry)):
        v = np.zeros(len(PARAM_NAMES))
        v[3 * i:3 * i + 3] = e
        v[PARAM_INDEX[f'dl{i + 1}']] = -1.0
        directions[f'joint {i + 1} along leg {i + 1} (d{i + 1} along the leg, '
                   f'dl{i + 1} opposite)'] = v
    out = {}
    for name, v in directions.items():
        scaled = v[free] / TOLERANCES[free]
        if np.linalg.norm(scaled) > 0:
            out[name] = scaled / np.linalg.norm(scaled)
    return out


def describe(direction_scaled, free, name='combination', **extra):
    """A direction of the scaled free space as a JSON-able dict in file units.

    ``coefficients``: the non-negligible terms, rounded, largest magnitude 1;
    ``vector``: all 21 components (mm, deg), same normalisation, unrounded.
    """
    vector = np.zeros(len(PARAM_NAMES))
    vector[free] = direction_scaled * TOLERANCES[free]
    coeffs = to_file_units(vector)
    largest = max(abs(v) for v in coeffs.values())
    exact = [v / largest for v in coeffs.values()]
    coeffs = {k: v / largest for k, v in coeffs.items() if abs(v) > 0.02 * largest}
    sign = 1.0 if max(coeffs.values(), key=abs) > 0 else -1.0
    coeffs = {k: round(sign * v, 4) for k, v in coeffs.items()}
    terms = sorted(coeffs.items(), key=lambda kv: -abs(kv[1]))
    expression = ' '.join(f'{"+" if c > 0 else "-"} {abs(c):.3g} {n}' for n, c in terms)
    expression = expression.removeprefix('+ ')
    for prefix in ('1 ', '- 1 ', '+ 1 '):
        expression = expression.replace(f' {prefix}', f' {prefix[:-2]}')
    expression = expression.removeprefix('1 ')
    return dict({'name': name, 'expression': expression.replace('  ', ' '),
                 'coefficients': coeffs, 'vector': [sign * v for v in exact]}, **extra)


def complement(basis, size):
    """Orthonormal basis (size, size - r) of the complement of ``basis`` (size, r)."""
    if basis.shape[1] == 0:
        return np.eye(size)
    u, _, _ = np.linalg.svd(basis, full_matrices=True)
    return u[:, basis.shape[1]:]


def align(subspace, known):
    """Rotate an orthonormal ``subspace`` (n, k) so named directions in it come first.

    Returns a list of (name or None, unit vector) spanning the subspace.
    """
    out, remaining = [], subspace
    for name, unit in known.items():
        if remaining.shape[1] == 0:
            break
        coords = remaining.T @ unit
        if np.linalg.norm(coords) > 0.98:
            vector = remaining @ coords
            vector /= np.linalg.norm(vector)
            out.append((name, vector))
            q, sv, _ = np.linalg.svd(remaining - np.outer(vector, vector @ remaining),
                                     full_matrices=False)
            remaining = q[:, sv > 1e-6]
    out.extend((None, remaining[:, k]) for k in range(remaining.shape[1]))
    return out


def _equations(records):
    """Independent scalar equations the records give: 3 per distinct pose, 1 per home."""
    key = np.column_stack([records.plane_z, records.legs])
    rounded = np.round(key / DUPLICATE_TOLERANCE)
    poses = np.unique(rounded[records.is_pose], axis=0).shape[0]
    homes = np.unique(rounded[records.is_home], axis=0).shape[0]
    return 3 * poses + homes, poses, homes


def structural_rank(free, planes, base, z_weight, geometry):
    """Rank of the fitted parameters for a rich design on ``planes`` (no data needed)."""
    return _structural_rank_cached(tuple(int(i) for i in free), tuple(planes),
                                   np.asarray(base, dtype=float).tobytes(), float(z_weight),
                                   geometry)


@functools.lru_cache(maxsize=32)
def _structural_rank_cached(free, planes, base, z_weight, geometry):
    free = np.array(free)
    base = np.frombuffer(base)
    tilt = np.radians([0.0, 5.0, 10.0, 15.0, 20.0])
    azimuth = np.radians(np.arange(0.0, 360.0, 30.0))
    rows = []
    for plane in planes:
        s_home = home_legs(base, plane, geometry=geometry)
        axis = axis_from_tilt_azimuth(np.repeat(tilt, azimuth.size),
                                      np.tile(azimuth, tilt.size))
        ik = inverse(base, np.full(len(axis), plane), axis, geometry=geometry)
        legs = np.vstack([s_home, ik.legs[ik.ok]])
        rows.append((np.full(len(legs), plane), legs))
    plane_z = np.concatenate([r[0] for r in rows])
    legs = np.vstack([r[1] for r in rows])
    kind = np.where(np.concatenate([np.arange(len(r[1])) == 0 for r in rows]), 'home', 'pose')
    reference = MeasurementSet.from_arrays(plane_z, kind, legs, np.zeros((len(legs), 2)))
    problem = ResidualProblem(reference, base, free, z_weight, geometry)
    _, jac = problem.evaluate(np.zeros(free.size))
    s = np.linalg.svd(jac * TOLERANCES[free], compute_uv=False)
    return int(np.count_nonzero(s > 1e-8 * s[0]))


def check_records(records, options, free, base, geometry, limits):
    """Refuse records that cannot calibrate ``free``; return the structural rank.

    Raises
    ------
    TypeError
        ``records`` is not a MeasurementSet.
    CalibrationDataError
        No pose rows, legs outside the stroke or not assembled by ``base``, or
        fewer independent equations than identifiable parameters.
    """
    if not isinstance(records, MeasurementSet):
        raise TypeError(f'records: expected a MeasurementSet, got {type(records).__name__}')
    if records.n_poses == 0:
        raise CalibrationDataError('records: no pose rows (only home rows); nothing to fit')
    low = records.legs < limits.stroke_min
    high = records.legs > limits.stroke_max
    if (low | high).any():
        i = int(np.flatnonzero((low | high).any(axis=1))[0])
        raise CalibrationDataError(
            f'{records.labels[i]}: legs {records.legs[i].tolist()} mm outside the stroke '
            f'[{limits.stroke_min}, {limits.stroke_max}] mm')
    fk = forward(base, records.legs, geometry=geometry)
    if not np.all(fk.ok):
        i = int(np.flatnonzero(~np.asarray(fk.ok))[0])
        raise CalibrationDataError(
            f'{records.labels[i]}: legs {records.legs[i].tolist()} mm cannot be assembled by '
            f'the initial model ({fk.messages[i]})')
    equations, poses, homes = _equations(records)
    needed = structural_rank(free, records.planes, base, options.z_weight, geometry)
    if equations < needed:
        raise CalibrationDataError(
            f'records: {poses} distinct pose rows and {homes} home rows give {equations} '
            f'equations for {needed} identifiable parameters; measure at least '
            f'{math.ceil((needed - equations) / 3)} more distinct poses')
    return needed


def correlations(covariance, free, count=5):
    """The ``count`` strongest |correlations| between fitted parameters."""
    sub = covariance[np.ix_(free, free)]
    std = np.sqrt(np.diag(sub))
    good = std > 0
    out = []
    if good.sum() >= 2:
        idx = free[good]
        corr = sub[np.ix_(good, good)] / np.outer(std[good], std[good])
        i, j = np.triu_indices(idx.size, k=1)
        order = np.argsort(-np.abs(corr[i, j]))[:count]
        out = [{'a': PARAM_NAMES[idx[i[k]]], 'b': PARAM_NAMES[idx[j[k]]],
                'rho': float(corr[i[k], j[k]])} for k in order]
    return tuple(out)
