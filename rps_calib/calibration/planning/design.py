"""Pose designs: which (plane, tilt, azimuth) poses to measure.

``random``
    The paper's: tilt uniform in [0, 20]°, azimuth uniform in [0, 360)°,
    poses dealt round-robin to the planes.
``doptimal``
    D-optimal selection (maximum log-determinant of the information matrix
    of the identifiable parameters) from a candidate pool inside the machine
    limits: greedy selection, then Fedorov exchange until no swap helps.
``ioptimal``
    Selection that minimises the *predicted focus error* instead: the mean
    over docs/model.md's scoring grid (both planes) of trace(G M⁻¹ Gᵀ), where G
    is the linearised score of :func:`rps_calib.calibration.accuracy.evaluation.error_sensitivity`
    (an I-optimal design for the accuracy the product is judged by).

Both designed methods use the nominal model (the truth is unknown when the
poses are planned) and the record model of :mod:`rps_calib.calibration.identification.estimate`
(x, y relative to each plane's home, z weighted by ``z_weight``); the
information matrix lives in the tolerance-scaled parameter space restricted
to its identifiable subspace. A second plane (a gauge block of known height
on the table, e.g. 1215 mm = measuring plane + 200 mm) is simply another
entry of ``planes``; it gets its own home row when measured.
"""
import math
import numbers

import numpy as np

from rps_calib.calibration.accuracy.evaluation import error_sensitivity
from rps_calib.model.bounds import check_count, check_magnitude, fmt, LENGTH_MAX
from rps_calib.model.geometry import Geometry, MachineLimits, WORKING_TILT_DEG
from rps_calib.model.jacobians import focus_jacobians
from rps_calib.model.kinematics import axis_from_tilt_azimuth, home_legs, inverse
from rps_calib.calibration.campaign.measurements import PoseDesign
from rps_calib.model.parameters import TOLERANCES, ParameterSet

METHODS = ('random', 'doptimal', 'ioptimal')

#: Candidate pool: tilts (deg) and azimuth step (deg).
CANDIDATE_TILTS_DEG = (0.0, 2.5, 5.0, 7.5, 10.0, 12.5, 15.0, 17.5, 20.0)
CANDIDATE_AZIMUTH_STEP_DEG = 5.0
#: Leg-stroke margin kept free for the true machine's deviations from nominal, mm.
STROKE_MARGIN = 5.0


def random_design(n, planes=(1015.0,), rng=None, max_tilt_deg=WORKING_TILT_DEG):
    """The paper's random poses.

    Parameters
    ----------
    n : int
        Number of poses (>= 1).
    planes : sequence of float
        Plane heights, mm; poses are dealt round-robin.
    rng : numpy.random.Generator, optional
    max_tilt_deg : float
        Upper end of the uniform tilt, deg.

    Returns
    -------
    PoseDesign
    """
    n = _check_count(n)
    planes = _check_planes(planes)
    rng = np.random.default_rng() if rng is None else rng
    plane_z = np.array([planes[i % len(planes)] for i in range(n)])
    tilt = rng.uniform(0.0, max_tilt_deg, n)
    azimuth = rng.uniform(0.0, 360.0, n)
    return PoseDesign.from_degrees(
        plane_z, tilt, azimuth,
        comments=[f'method: random, poses: {n}, planes: {_plane_text(planes)}'])


def candidate_pool(planes, params=None, geometry=Geometry(), limits=MachineLimits()):
    """Candidate poses reachable by the (nominal) model inside the limits.

    Returns
    -------
    PoseDesign
        Poses on a (tilt, azimuth) lattice of every plane whose IK succeeds
        with :data:`STROKE_MARGIN` mm to spare on the stroke and whose table
        offset is inside the travel.
    """
    params = ParameterSet.nominal() if params is None else params
    tilts = np.radians(CANDIDATE_TILTS_DEG)
    azimuths = np.radians(np.arange(0.0, 360.0, CANDIDATE_AZIMUTH_STEP_DEG))
    plane_z, tilt, azimuth = [], [], []
    for plane in planes:
        t = np.concatenate([[0.0], np.repeat(tilts[tilts > 0], azimuths.size)])
        a = np.concatenate([[0.0], np.tile(azimuths, int(np.count_nonzero(tilts > 0)))])
        ik = inverse(params, np.full(t.size, plane), axis_from_tilt_azimuth(t, a),
                     geometry=geometry, limits=limits)
        s_home = home_legs(params, plane, geometry=geometry)
        home_xy = focus_jacobians(params, s_home, geometry=geometry)[0][:, :2]
        ok = (ik.ok & np.all(ik.legs >= limits.stroke_min + STROKE_MARGIN, axis=1)
              & np.all(ik.legs <= limits.stroke_max - STROKE_MARGIN, axis=1)
              & np.all(np.abs(ik.focus[:, :2] - home_xy) <= limits.table_travel, axis=1))
        plane_z.append(np.full(int(ok.sum()), plane))
        tilt.append(t[ok])
        azimuth.append(a[ok])
    return PoseDesign(np.concatenate(plane_z), np.concatenate(tilt), np.concatenate(azimuth))


def candidate_rows(params, pool, z_weight=10.0, geometry=Geometry(), limits=MachineLimits()):
    """Record-model rows of every candidate and of each plane's home, tolerance-scaled.

    Returns
    -------
    blocks : ndarray, shape (C, 3, 21)
        Rows (x, y, ``z_weight`` z) of each candidate's residual Jacobian at ``params``
        (its x, y relative to its plane's home), times :data:`TOLERANCES`.
    home : ndarray, shape (P, 21)
        ``z_weight`` z row of each plane's home record (``pool.planes`` order), scaled.
    """
    ik = inverse(params, pool.plane_z, pool.axes, geometry=geometry, limits=limits)
    planes = pool.planes
    s_home = np.array([home_legs(params, z, geometry=geometry) for z in planes])
    _, _, d_home = focus_jacobians(params, s_home, geometry=geometry)
    _, _, d_pose = focus_jacobians(params, ik.legs, geometry=geometry)
    which = np.array([planes.index(z) for z in pool.plane_z])
    blocks = np.array(d_pose)
    blocks[:, :2] -= np.asarray(d_home)[which, :2]
    blocks[:, 2] *= z_weight
    home = z_weight * np.asarray(d_home)[:, 2]
    return blocks * TOLERANCES, home * TOLERANCES


def information_blocks(pool, params=None, z_weight=10.0, geometry=Geometry(),
                       limits=MachineLimits(), rank_tolerance=1e-8):
    """Per-candidate information rows in the identifiable, tolerance-scaled space.

    Returns
    -------
    blocks : ndarray, shape (C, 3, r)
        Rows (x, y, weighted z) of each candidate's residual Jacobian.
    home : ndarray, shape (P, r)
        Weighted z row of each plane's home record (always measured).
    basis : ndarray, shape (21, r)
        Orthonormal basis (scaled space) of the identifiable directions.
    """
    params = ParameterSet.nominal() if params is None else params
    blocks, home = candidate_rows(params, pool, z_weight, geometry, limits)
    stacked = np.vstack([blocks.reshape(-1, TOLERANCES.size), home])
    _, s, vt = np.linalg.svd(stacked, full_matrices=False)
    basis = vt[s > rank_tolerance * s[0]].T
    return blocks @ basis, home @ basis, basis


def _logdet_gain(blocks, inverse_m):
    """log det(I + A M⁻¹ Aᵀ) for every block A, shape (C,)."""
    inner = np.einsum('cik,kl,cjl->cij', blocks, inverse_m, blocks)
    inner += np.eye(blocks.shape[1])
    return np.linalg.slogdet(inner)[1]


def _trace_gain(blocks, inverse_m, weight):
    """Reduction of trace(W M⁻¹) when adding each block A, shape (C,)."""
    am = np.einsum('cik,kl->cil', blocks, inverse_m)
    inner = np.einsum('cil,cjl->cij', am, blocks) + np.eye(blocks.shape[1])
    amw = np.einsum('cil,lm->cim', am, weight)
    lhs = np.einsum('cim,cjm->cij', amw, am)
    return np.einsum('cij,cji->c', np.linalg.inv(inner), lhs)


def _select(blocks, home, n, criterion, weight=None, exchange_passes=6):
    """Greedy selection plus Fedorov exchange of ``n`` distinct candidates."""
    r = blocks.shape[2]
    info_home = home.T @ home + 1e-9 * np.eye(r)

    def gain(inverse_m):
        if criterion == 'd':
            return _logdet_gain(blocks, inverse_m)
        return _trace_gain(blocks, inverse_m, weight)

    chosen = []
    info = info_home.copy()
    for _ in range(n):
        g = gain(np.linalg.inv(info))
        g[chosen] = -np.inf
        best = int(np.argmax(g))
        chosen.append(best)
        info += blocks[best].T @ blocks[best]

    def objective(m):
        if criterion == 'd':
            return np.linalg.slogdet(m)[1]
        return -np.trace(weight @ np.linalg.inv(m))

    current = objective(info)
    for _ in range(exchange_passes):
        improved = False
        for k in range(n):
            out = chosen[k]
            reduced = info - blocks[out].T @ blocks[out]
            g = gain(np.linalg.inv(reduced))
            g[chosen] = -np.inf
            best = int(np.argmax(g))
            trial = reduced + blocks[best].T @ blocks[best]
            value = objective(trial)
            if value > current + 1e-9 * abs(current):
                chosen[k], info, current, improved = best, trial, value, True
        if not improved:
            break
    return chosen, current


def optimal_design(n, planes=(1015.0,), method='doptimal', z_weight=10.0, geometry=Geometry(),
                   limits=MachineLimits()):
    """D- or I-optimal poses from the candidate pool (nominal model).

    Parameters
    ----------
    n : int
        Number of poses (distinct candidates), >= 1.
    planes : sequence of float
        Plane heights available, mm; the criterion decides how many poses
        each gets.
    method : str
        ``'doptimal'`` or ``'ioptimal'``.
    z_weight : float
        Weight of the z residuals, as in the identification.

    Returns
    -------
    PoseDesign
        Poses grouped by plane, comments naming the method and criterion.
    """
    n = _check_count(n)
    planes = _check_planes(planes)
    if method not in ('doptimal', 'ioptimal'):
        raise ValueError(f'method: {method!r}, expected doptimal or ioptimal')
    pool = candidate_pool(planes, geometry=geometry, limits=limits)
    if len(pool) < n:
        raise ValueError(f'poses: {n} requested, the candidate pool on planes '
                         f'{_plane_text(planes)} has only {len(pool)} reachable poses')
    blocks, home, basis = information_blocks(pool, z_weight=z_weight, geometry=geometry,
                                             limits=limits)
    weight = None
    if method == 'ioptimal':
        weight = np.zeros((basis.shape[1], basis.shape[1]))
        count = 0
        for _, _, jac, ok in error_sensitivity(ParameterSet.nominal(), geometry=geometry):
            g = (jac[ok] * TOLERANCES) @ basis
            weight += np.einsum('tik,til->kl', g, g)
            count += int(ok.sum())
        weight /= count
    chosen, value = _select(blocks, home, n, 'd' if method == 'doptimal' else 'i', weight)
    chosen = sorted(chosen, key=lambda i: (planes.index(pool.plane_z[i]), i))
    criterion = (f'log det M = {value:.6g}' if method == 'doptimal'
                 else f'mean predicted |e|^2 per unit variance = {-value:.6g}')
    return PoseDesign(pool.plane_z[chosen], pool.tilt[chosen], pool.azimuth[chosen],
                      comments=[f'method: {method}, poses: {n}, planes: {_plane_text(planes)}',
                                f'criterion: {criterion} (nominal model, z_weight {z_weight})'])


def make_design(n, method='random', planes=(1015.0,), rng=None, z_weight=10.0,
                geometry=Geometry(), limits=MachineLimits()):
    """Dispatch to :func:`random_design` or :func:`optimal_design` by ``method``."""
    if method == 'random':
        return random_design(n, planes, rng)
    if method in ('doptimal', 'ioptimal'):
        return optimal_design(n, planes, method, z_weight, geometry, limits)
    raise ValueError(f'method: {method!r}, expected one of {", ".join(METHODS)}')


def _check_count(n):
    if isinstance(n, bool) or not isinstance(n, numbers.Real) or not math.isfinite(n) \
            or int(n) != n or n < 1:
        raise ValueError(f'poses: {fmt(n)}, must be an integer >= 1')
    check_count('poses', int(n))
    return int(n)


def _check_planes(planes):
    check_magnitude('planes', planes, LENGTH_MAX, 'mm')
    try:
        planes = tuple(float(z) for z in planes)
    except (TypeError, ValueError):
        raise ValueError(f'planes: {fmt(planes)} is not a sequence of heights (mm)') from None
    if not planes:
        raise ValueError('planes: empty; give at least one plane height (mm)')
    if any(not math.isfinite(z) or z <= 0 for z in planes) or len(set(planes)) != len(planes):
        raise ValueError(f'planes: {planes} must be distinct finite heights > 0 mm')
    return planes


def _plane_text(planes):
    return ','.join(f'{z:g}' for z in planes)
