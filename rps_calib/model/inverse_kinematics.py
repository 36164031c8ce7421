"""Hybrid inverse kinematics (IK) of the 3-RPS machine and its home pose, batched.

:func:`inverse`: focus height z* and focus axis k* -> leg inputs, focus x-y
and the table offset, in the base frame of ``docs/model.md``, mm. Closed form:
with K = k* fixed the three leg-plane conditions are linear in (c_x, c_y,
cos g, sin g), g the platform's rotation about K, leaving one equation
``P cos g + Q sin g = T``. :func:`home_legs`: equal leg inputs that put the
focus at a given height.

Conventions of the code (``docs/model.md`` states the model they solve):

* The platform's rotation about K is the root closest to the nominal one (I
  nearest the projection of x onto the platform plane); the other root is the
  platform turned by about 180 deg, which this machine cannot reach.
* ``target_xy=None`` means the target is at the table origin (0, 0).

Examples
--------
>>> ik = inverse(None, 1015.0, axis_from_tilt_azimuth(np.radians(20.0), 0.0))
>>> np.round(ik.legs[0], 4)
array([741.4017, 811.8765, 811.8765])
"""
import dataclasses
import math

import numpy as np

from rps_calib.model.bounds import check_ik_inputs
from rps_calib.model.forward_kinematics import FK_MAX_ITER, FK_TOL, PoseRows
from rps_calib.model.geometry import Geometry, MachineLimits
from rps_calib.model.parameters import check_params
from rps_calib.model.jacobians import focus_jacobians_rows
from rps_calib.model.limits import ik_status
from rps_calib.model.machine import BLOCK_ROWS, as_column, as_rows, machine
from rps_calib.model.status import INVALID, KinematicsError, Status, ik_message

#: Tolerance on the norm of an IK axis: |norm - 1| must not exceed it.
AXIS_NORM_TOL = 1e-6


@dataclasses.dataclass(eq=False)
class IKResult(PoseRows):
    """Hybrid inverse kinematics of N targets; base frame, mm.

    Attributes
    ----------
    legs : (N, 3) leg inputs s_i, mm.
    focus : (N, 3) focus F (F_z is the target height).
    table_offset : (N, 2) table offset ``F_xy - target_xy``, mm.
    vertices : (N, 3, 3) spherical joint centres (row i is a_{i+1}).
    centre : (N, 3) platform centre c.
    frame : (N, 3, 3) platform frame, rows I, J, K (K is the target axis).
    leg_angles : (N, 3) psi_i, rad.
    status : (N,) int, :class:`Status` bit flags; 0 = OK.
    ok : (N,) bool.
    messages : list of N str, empty for OK rows.
    """

    legs: np.ndarray
    focus: np.ndarray
    table_offset: np.ndarray
    vertices: np.ndarray
    centre: np.ndarray
    frame: np.ndarray
    leg_angles: np.ndarray
    status: np.ndarray
    ok: np.ndarray
    messages: list


def axis_from_tilt_azimuth(tilt, azimuth):
    """Unit focus axis k = (sin t cos a, sin t sin a, cos t) from tilt t and azimuth a (rad).

    Returns an array of shape ``broadcast(tilt, azimuth).shape + (3,)``.
    """
    tilt, azimuth = np.broadcast_arrays(np.asarray(tilt, float), np.asarray(azimuth, float))
    st = np.sin(tilt)
    return np.stack([st * np.cos(azimuth), st * np.sin(azimuth), np.cos(tilt)], axis=-1)


def tilt_azimuth_from_axis(axis):
    """Return (tilt, azimuth) in rad of unit axes (..., 3); azimuth in [0, 2 pi)."""
    k = np.asarray(axis, float)
    tilt = np.arccos(np.clip(k[..., 2], -1.0, 1.0))
    azimuth = np.mod(np.arctan2(k[..., 1], k[..., 0]), 2.0 * np.pi)
    return tilt, azimuth


def inverse(params, height, axis, target_xy=None, geometry=Geometry(),
            limits=MachineLimits()):
    """Hybrid inverse kinematics: focus height and axis -> leg inputs and table offset.

    Parameters
    ----------
    params : ParameterSet, array (21,) in vector units (mm, rad), or None (nominal)
    height : float or array (N,)
        Target focus height z*, mm (base frame).
    axis : array (N, 3) or (3,)
        Target focus axis k* (unit vector, |norm - 1| <= AXIS_NORM_TOL); see
        :func:`axis_from_tilt_azimuth`.
    target_xy : array (N, 2) or (2,), or None
        Target x-y in the base frame, mm; None is the table origin (0, 0).
    geometry : Geometry
    limits : MachineLimits or None
        Limits for the stroke, tilt and table-travel checks; None: no limit checks.

    Returns
    -------
    IKResult
        Rows broadcast to a common N. ``NO_SOLUTION`` / ``OFF_BRANCH`` rows hold NaN;
        rows flagged only by limits hold the computed values.

    Raises
    ------
    ValueError
        Inputs of the wrong shape, not finite, beyond their physical bound
        (:class:`~rps_calib.model.bounds.BoundsError`), or an axis that is not a unit
        vector.
    """
    check_params(params)
    check_ik_inputs(height, axis, target_xy)
    m = machine(params, geometry)
    z = as_column(height, 'height')
    k = as_rows(axis, 'axis', 3)
    norm = np.sqrt((k * k).sum(axis=1))
    bad = np.abs(norm - 1.0) > AXIS_NORM_TOL
    if bad.any():
        r = int(np.flatnonzero(bad)[0])
        raise ValueError(f'axis[{r}] has norm {norm[r]:.9g}: expected a unit vector '
                         f'(|norm - 1| <= {AXIS_NORM_TOL:g})')
    k = k / norm[:, None]
    xy = np.zeros((1, 2)) if target_xy is None else as_rows(target_xy, 'target_xy', 2)
    sizes = {len(z), len(k), len(xy)} - {1}
    if len(sizes) > 1:
        raise ValueError(f'height, axis and target_xy have different row counts: '
                         f'{len(z)}, {len(k)}, {len(xy)}')
    n = sizes.pop() if sizes else 1
    z, k, xy = (np.broadcast_to(a, (n,) + a.shape[1:]) for a in (z, k, xy))
    return inverse_rows(m, z, k, xy, limits)


def _ik_block(m, z, k):
    """Closed-form IK of one block: return ``(table, hv)``.

    ``table`` (n, 27): legs (3), focus (3), vertices (9), centre (3), I (3), J (3), K (3);
    ``hv`` (n, 6): h_i, v_i of the legs. Rows without a solution hold NaN.
    """
    n = z.shape[0]
    kx, ky, kz = k[:, 0], k[:, 1], k[:, 2]
    table = np.empty((n, 27))
    hv = np.empty((n, 6))
    # Basis of the platform plane: e1 = unit projection of x, e2 = k x e1.
    s = 1.0 / np.sqrt(1.0 - kx * kx)
    e1 = ((1.0 - kx * kx) * s, -kx * ky * s, -kx * kz * s)
    e2 = (ky * e1[2] - kz * e1[1], kz * e1[0] - kx * e1[2], kx * e1[1] - ky * e1[0])
    # Leg-plane condition i, with I = C e1 + S e2, J = C e2 - S e1 (g = rotation about k):
    # n_i . (c_x, c_y) + mc_i C + ms_i S = rhs_i.
    mc, ms = [], []
    for i in range(3):
        nx, ny = m.n[i]
        e1n = e1[0] * nx + e1[1] * ny
        e2n = e2[0] * nx + e2[1] * ny
        bx, by = m.b[i]
        mc.append(bx * e1n + by * e2n)
        ms.append(bx * e2n - by * e1n)
    # Eliminate c_x, c_y with the left null vector w: P C + Q S = T.
    P = m.w[0] * mc[0] + m.w[1] * mc[1] + m.w[2] * mc[2]
    Q = m.w[0] * ms[0] + m.w[1] * ms[1] + m.w[2] * ms[2]
    ratio = m.T / np.hypot(P, Q)
    g0 = np.arctan2(Q, P)
    half = np.arccos(ratio)                     # NaN where |ratio| > 1: no solution
    ga, gb = g0 + half, g0 - half
    gam = np.where(np.cos(ga) >= np.cos(gb), ga, gb)
    C, S = np.cos(gam), np.sin(gam)
    res = [m.rhs[i] - mc[i] * C - ms[i] * S for i in range(3)]
    pi = m.pinv
    cx = pi[0][0] * res[0] + pi[0][1] * res[1] + pi[0][2] * res[2]
    cy = pi[1][0] * res[0] + pi[1][1] * res[1] + pi[1][2] * res[2]
    ii = [C * e1[q] + S * e2[q] for q in range(3)]
    jj = [C * e2[q] - S * e1[q] for q in range(3)]
    kk = (kx, ky, kz)
    c = (cx, cy, z - (m.xf * ii[2] + m.yf * jj[2] + m.zfp * kz))
    for i in range(3):
        bx, by = m.b[i]
        a = [c[q] + bx * ii[q] + by * jj[q] for q in range(3)]
        lx, ly, lz = a[0] - m.A[i][0], a[1] - m.A[i][1], a[2] - m.A[i][2]
        hv[:, i] = lx * m.u[i][0] + ly * m.u[i][1]
        hv[:, 3 + i] = lz
        table[:, i] = np.sqrt(lx * lx + ly * ly + lz * lz) - m.dl[i]
        for q in range(3):
            table[:, 6 + 3 * i + q] = a[q]
    for q in range(3):
        table[:, 3 + q] = c[q] + m.xf * ii[q] + m.yf * jj[q] + m.zfp * kk[q]
        table[:, 15 + q] = c[q]
        table[:, 18 + q] = ii[q]
        table[:, 21 + q] = jj[q]
        table[:, 24 + q] = kk[q]
    return table, hv


def inverse_rows(m, z, k, xy, limits):
    """IK on validated inputs: z (N,), unit k (N, 3), xy (N, 2); limits or None."""
    n = z.shape[0]
    table = np.empty((n, 27))
    hv = np.empty((n, 6))
    with np.errstate(invalid='ignore', divide='ignore'):
        for lo in range(0, n, BLOCK_ROWS):
            hi = min(lo + BLOCK_ROWS, n)
            table[lo:hi], hv[lo:hi] = _ik_block(m, z[lo:hi], k[lo:hi])
        kz = k[:, 2]
        legs, focus = table[:, :3], table[:, 3:6]
        solvable = np.isfinite(table[:, :6]).all(axis=1)
    offset = focus[:, :2] - xy
    status = ik_status(legs, offset, hv, kz, solvable, m.h_min, limits)
    valid = (status & INVALID) == 0
    angles = np.arctan2(hv[:, 3:], hv[:, :3])
    ok = status == 0
    messages = [''] * n
    if not ok.all():
        for r in np.flatnonzero(~ok):
            messages[r] = ik_message(legs[r], offset[r], hv[r], kz[r], int(status[r]),
                                     limits, m.h_min)
        table[~valid] = np.nan
        offset[~valid] = np.nan
        angles[~valid] = np.nan
    return IKResult(legs=legs, focus=focus, table_offset=offset,
                    vertices=table[:, 6:15].reshape(n, 3, 3), centre=table[:, 15:18],
                    frame=table[:, 18:27].reshape(n, 3, 3), leg_angles=angles, status=status,
                    ok=ok, messages=messages)


def home_legs(params, height, geometry=Geometry(), *, tol=FK_TOL, max_iter=FK_MAX_ITER):
    """Equal leg inputs s (3,) that put the focus at ``height`` (mm): the home pose.

    The platform is level only on a nominal machine. Solved by Newton on the common
    leg input with dF_z/ds from implicit differentiation, to |F_z - height| <= tol.

    Raises
    ------
    KinematicsError
        If no equal-leg assembly reaches ``height``.
    """
    check_params(params)
    check_ik_inputs(height)
    m = machine(params, geometry)
    z = float(as_column(height, 'height')[0]) if np.ndim(height) == 0 else None
    if z is None:
        raise ValueError(f'height: expected a scalar, got shape {np.shape(height)}')
    start = inverse_rows(m, np.array([z]), np.array([[0.0, 0.0, 1.0]]), np.zeros((1, 2)), None)
    s = float(start.legs[0].mean())
    for _ in range(max_iter):
        if not math.isfinite(s):
            break
        try:
            F, dF_ds, _ = focus_jacobians_rows(m, np.array([[s, s, s]]), want_params=False)
        except KinematicsError:
            break
        err = F[0, 2] - z
        s -= err / dF_ds[0, 2].sum()
        if abs(err) <= tol:
            return np.array([s, s, s])
    raise KinematicsError(f'home_legs: no equal-leg pose puts the focus at height {z} mm',
                          np.array([int(Status.NOT_CONVERGED)]), np.array([0]))
