"""Forward kinematics (FK) of the 3-RPS machine, batched over poses.

Leg inputs s (N, 3) -> vertices a_i, platform frame (c, I, J, K) and focus F,
in the base frame of ``docs/model.md``, mm. Newton on the three leg angles
psi_i with the analytic 3x3 Jacobian of the closure equations.

Conventions of the code (``docs/model.md`` states the model they solve):

* Leg angle psi_i is measured in the leg plane from the outward horizontal
  direction u_i towards +z: a_i = A_i + L_i (cos psi_i u_i + sin psi_i z);
  ``h_i = L_i cos psi_i``, ``v_i = L_i sin psi_i``.
* Newton starts from the level pose; rows where it fails are retried by
  continuation from equal legs; rows that still fail are ``NOT_CONVERGED``.
  Branch and limit flags: :mod:`rps_calib.model.limits`.

Two paths give the same rows: below :data:`_SCALAR_ROWS` rows the Newton
kernel runs row by row on Python floats (an N = 1 call is about ten times
faster than through numpy, ``bench/bench_kinematics.py``), above in blocks on
numpy columns. The kernels are written once for both.

Examples
--------
>>> res = forward(None, [800.0, 850.0, 900.0])     # None: the nominal machine
>>> np.round(res.focus[0], 4)
array([  85.0204,   54.4414, 1069.4395])
"""
import dataclasses
import math

import numpy as np

from rps_calib.model.bounds import check_fk_inputs
from rps_calib.model.geometry import Geometry
from rps_calib.model.parameters import check_params
from rps_calib.model.limits import fk_status
from rps_calib.model.machine import BLOCK_ROWS, as_rows, machine
from rps_calib.model.status import INVALID, fk_message

#: Default convergence tolerance of FK: largest leg-tip step of the last Newton
#: iteration, mm (the error left after it is far smaller: Newton converges quadratically).
FK_TOL = 1e-9

#: Default iteration cap of the FK Newton solver.
FK_MAX_ITER = 50

#: Below this many rows FK runs row by row on Python floats (less call overhead).
_SCALAR_ROWS = 16

#: Leg-input steps of the FK continuation fallback (equal legs -> target).
_CONTINUATION_STEPS = 16


class PoseRows:
    """What FK and IK results share: rows of poses with a platform ``frame`` (N, 3, 3)."""

    @property
    def axis(self):
        """(N, 3) focus axis K."""
        return self.frame[:, 2]


@dataclasses.dataclass(eq=False)
class FKResult(PoseRows):
    """Forward kinematics of N rows; all arrays in the base frame, mm.

    Attributes
    ----------
    legs : (N, 3) leg inputs s_i as given, mm.
    vertices : (N, 3, 3) spherical joint centres; ``vertices[n, i]`` is a_{i+1}.
    centre : (N, 3) platform centre c.
    frame : (N, 3, 3) platform frame, rows I, J, K (unit vectors).
    focus : (N, 3) focus F.
    leg_angles : (N, 3) psi_i, rad (pi/2 < psi < pi on the assembly branch).
    status : (N,) int, :class:`~rps_calib.model.status.Status` bit flags; 0 = OK.
    ok : (N,) bool, ``status == 0``.
    messages : list of N str, empty for OK rows, else the reasons.
    """

    legs: np.ndarray
    vertices: np.ndarray
    centre: np.ndarray
    frame: np.ndarray
    focus: np.ndarray
    leg_angles: np.ndarray
    status: np.ndarray
    ok: np.ndarray
    messages: list

    @property
    def tilt(self):
        """(N,) tilt of K from z, rad."""
        return np.arccos(np.clip(self.frame[:, 2, 2], -1.0, 1.0))

    @property
    def azimuth(self):
        """(N,) azimuth of K around z from x, rad in [0, 2 pi)."""
        return _azimuth(self.frame[:, 2])


def _newton_step(h, v, kh, m):
    """One Newton step on the leg angles: return the angle increments (d0, d1, d2).

    ``h[i] = L_i cos psi_i``, ``v[i] = L_i sin psi_i``; ``kh[k]`` the constant part of
    the halved closure residual of pair k. Floats or equally shaped arrays.
    """
    h0, h1, h2 = h
    v0, v1, v2 = v
    c, al, be, dz = m.cos, m.alpha, m.beta, m.dz
    # pair 0: vertices (0, 1)
    t = c[0] * h1 - al[0]
    g0 = kh[0] - h0 * t - v0 * v1 - be[0] * h1 + dz[0] * (v0 - v1)
    p0 = v0 * t + h0 * (dz[0] - v1)
    q0 = v1 * (c[0] * h0 + be[0]) - h1 * (v0 + dz[0])
    # pair 1: vertices (1, 2)
    t = c[1] * h2 - al[1]
    g1 = kh[1] - h1 * t - v1 * v2 - be[1] * h2 + dz[1] * (v1 - v2)
    p1 = v1 * t + h1 * (dz[1] - v2)
    q1 = v2 * (c[1] * h1 + be[1]) - h2 * (v1 + dz[1])
    # pair 2: vertices (2, 0)
    t = c[2] * h0 - al[2]
    g2 = kh[2] - h2 * t - v2 * v0 - be[2] * h0 + dz[2] * (v2 - v0)
    p2 = v2 * t + h2 * (dz[2] - v0)
    q2 = v0 * (c[2] * h2 + be[2]) - h0 * (v2 + dz[2])
    # Solve [[p0, q0, 0], [0, p1, q1], [q2, 0, p2]] d = -g (Cramer).
    inv = -1.0 / (p0 * p1 * p2 + q0 * q1 * q2)
    d0 = (p2 * (g0 * p1 - q0 * g1) + q0 * q1 * g2) * inv
    d1 = (p0 * (g1 * p2 - q1 * g2) + q1 * q2 * g0) * inv
    d2 = (p1 * (g2 * p0 - q2 * g0) + q2 * q0 * g1) * inv
    return d0, d1, d2


def _rotate(h, v, d, L):
    """Turn (h, v) by the angle increment d and renormalise to length L."""
    nh = h - v * d
    nv = v + h * d
    scale = L / (nh * nh + nv * nv) ** 0.5
    return nh * scale, nv * scale


def _pose_columns(h, v, m):
    """Vertices, centre, frame and focus from the leg components, as 24 columns."""
    A, u = m.A, m.u
    ax = [A[i][0] + h[i] * u[i][0] for i in range(3)]
    ay = [A[i][1] + h[i] * u[i][1] for i in range(3)]
    az = [A[i][2] + v[i] for i in range(3)]
    cx = (ax[0] + ax[1] + ax[2]) * (1.0 / 3.0)
    cy = (ay[0] + ay[1] + ay[2]) * (1.0 / 3.0)
    cz = (az[0] + az[1] + az[2]) * (1.0 / 3.0)
    xx, xy, xz = ax[1] - ax[0], ay[1] - ay[0], az[1] - az[0]
    yx, yy, yz = ax[2] - ax[0], ay[2] - ay[0], az[2] - az[0]
    nx = xy * yz - xz * yy
    ny = xz * yx - xx * yz
    nz = xx * yy - xy * yx
    s = 1.0 / (nx * nx + ny * ny + nz * nz) ** 0.5
    kx, ky, kz = nx * s, ny * s, nz * s
    mx, my, mz = ax[0] - cx, ay[0] - cy, az[0] - cz
    s = 1.0 / (mx * mx + my * my + mz * mz) ** 0.5
    ix, iy, iz = mx * s, my * s, mz * s
    jx = ky * iz - kz * iy
    jy = kz * ix - kx * iz
    jz = kx * iy - ky * ix
    xf, yf, zfp = m.xf, m.yf, m.zfp
    fx = cx + xf * ix + yf * jx + zfp * kx
    fy = cy + xf * iy + yf * jy + zfp * ky
    fz = cz + xf * iz + yf * jz + zfp * kz
    return (ax[0], ay[0], az[0], ax[1], ay[1], az[1], ax[2], ay[2], az[2],
            cx, cy, cz, ix, iy, iz, jx, jy, jz, kx, ky, kz, fx, fy, fz)


def _fk_scalar(m, s, tol, max_iter):
    """FK of one row on Python floats: return (h, v, last step in mm)."""
    L = [s[i] + m.dl[i] for i in range(3)]
    kh = [m.k0[k] + 0.5 * (L[k] ** 2 + L[(k + 1) % 3] ** 2) for k in range(3)]
    h0 = m.h_start
    h = [h0, h0, h0]
    v = [(Li * Li - h0 * h0) ** 0.5 if Li > -h0 else math.nan for Li in L]
    step = math.inf
    for _ in range(max_iter):
        d = _newton_step(h, v, kh, m)
        for i in range(3):
            h[i], v[i] = _rotate(h[i], v[i], d[i], L[i])
        step = max(abs(d[0]) * L[0], abs(d[1]) * L[1], abs(d[2]) * L[2])
        if not step > tol:  # also stops on NaN
            break
    return h, v, step


def _fk_block(m, s, tol, max_iter, start=None):
    """FK of one block of rows on numpy columns: return (h, v, last step in mm).

    ``start``: (h, v) lists of columns to start from (rescaled to the new leg
    lengths); default the level pose. Rows still moving after a few iterations are
    compacted so a bad row does not keep the whole block iterating.
    """
    L = [s[:, i] + m.dl[i] for i in range(3)]
    kh = [m.k0[k] + 0.5 * (L[k] * L[k] + L[(k + 1) % 3] * L[(k + 1) % 3]) for k in range(3)]
    h0 = m.h_start
    with np.errstate(invalid='ignore', divide='ignore'):
        if start is None:
            v = [np.sqrt(Li * Li - h0 * h0) for Li in L]
            h = [np.full_like(Li, h0) for Li in L]
        else:
            scale = [Li / np.hypot(hi, vi) for Li, hi, vi in zip(L, *start)]
            h = [hi * f for hi, f in zip(start[0], scale)]
            v = [vi * f for vi, f in zip(start[1], scale)]
        n = s.shape[0]
        step = np.full(n, np.inf)
        rows = None  # None: all rows are active; else the indices of the active rows
        wh, wv, wL, wkh = h, v, L, kh
        for it in range(max_iter):
            d = _newton_step(wh, wv, wkh, m)
            for i in range(3):
                wh[i], wv[i] = _rotate(wh[i], wv[i], d[i], wL[i])
            st = np.maximum(np.maximum(np.abs(d[0]) * wL[0], np.abs(d[1]) * wL[1]),
                            np.abs(d[2]) * wL[2])
            moving = ~(st <= tol)
            if rows is None:
                step = st
            else:
                step[rows] = st
            if not moving.any():
                break
            if it >= 3 and np.count_nonzero(moving) * 2 < moving.size:
                if rows is None:
                    h, v = wh, wv
                    rows = np.flatnonzero(moving)
                else:
                    for i in range(3):
                        h[i][rows] = wh[i]
                        v[i][rows] = wv[i]
                    rows = rows[moving]
                wh = [x[rows] for x in h]
                wv = [x[rows] for x in v]
                wL = [x[rows] for x in L]
                wkh = [x[rows] for x in kh]
        if rows is None:
            h, v = wh, wv
        else:
            for i in range(3):
                h[i][rows] = wh[i]
                v[i][rows] = wv[i]
    return h, v, step


def _fk_continuation(m, s, tol, max_iter, steps=_CONTINUATION_STEPS):
    """FK by continuation from equal legs to ``s`` (n, 3): the fallback for rows where
    Newton from the level pose did not converge. Returns (h, v, last step in mm)."""
    mean = s.mean(axis=1, keepdims=True)
    h, v, step = _fk_block(m, np.repeat(mean, 3, axis=1), tol, max_iter)
    for tau in np.linspace(0.0, 1.0, steps + 1)[1:]:
        h, v, step = _fk_block(m, mean + tau * (s - mean), tol, max_iter, start=(h, v))
    return h, v, step


def forward(params, legs, geometry=Geometry(), limits=None, *, tol=FK_TOL,
            max_iter=FK_MAX_ITER):
    """Forward kinematics: leg inputs -> vertices, platform frame and focus.

    Parameters
    ----------
    params : ParameterSet, array (21,) in vector units (mm, rad), or None (nominal)
    legs : array_like (N, 3) or (3,)
        Leg inputs s_i, mm (actual leg length s_i + dl_i). Must be finite.
    geometry : Geometry
    limits : MachineLimits or None
        If given, rows outside the stroke or beyond ``tilt_max`` are flagged
        ``OUT_OF_STROKE`` / ``TILT_LIMIT`` (their pose is still computed). None: the
        pure geometry, no limit checks.
    tol : float
        Convergence tolerance, mm: Newton stops when no leg tip moved more than
        ``tol`` in the last iteration.
    max_iter : int
        Iteration cap; rows not converged by then are ``NOT_CONVERGED``.

    Returns
    -------
    FKResult
        N rows (a (3,) input gives N = 1). Rows that are ``NOT_CONVERGED`` or
        ``OFF_BRANCH`` hold NaN geometry.

    Raises
    ------
    ValueError
        ``legs`` of the wrong shape or not finite; ``params`` invalid;
        :class:`~rps_calib.model.bounds.BoundsError` (a ValueError) for a value beyond
        its physical bound.
    """
    check_params(params)
    check_fk_inputs(legs)
    m = machine(params, geometry)
    s = as_rows(legs, 'legs', 3)
    return forward_rows(m, s, limits, tol, max_iter)


def forward_rows(m, s, limits=None, tol=FK_TOL, max_iter=FK_MAX_ITER):
    """FK on validated inputs: ``m`` from :func:`~rps_calib.model.machine.machine`,
    ``s`` float (N, 3)."""
    n = s.shape[0]
    table = np.empty((n, 24))   # vertices (9), centre, I, J, K, focus (3 each)
    hv = np.empty((n, 6))       # h_i = L_i cos psi_i, then v_i = L_i sin psi_i
    solve = _solve_rows if n < _SCALAR_ROWS else _solve_blocks
    step = solve(m, s, table, hv, tol, max_iter)
    status = fk_status(s, hv, table[:, 20], step <= tol, m.h_min, limits)
    return _fk_result(s, table, hv, step, status, max_iter, limits, m.h_min)


def _solve_rows(m, s, table, hv, tol, max_iter):
    """Fill ``table`` and ``hv`` row by row on Python floats; return the last steps (N,)."""
    step = np.empty(s.shape[0])
    for r, row in enumerate(s.tolist()):
        h, v, step[r] = _fk_scalar(m, row, tol, max_iter)
        if not step[r] <= tol:
            hc, vc, sc = _fk_continuation(m, s[r:r + 1], tol, max_iter)
            h, v, step[r] = [x[0] for x in hc], [x[0] for x in vc], sc[0]
        hv[r] = h + v
        table[r] = _pose_columns(h, v, m)
    return step


def _solve_blocks(m, s, table, hv, tol, max_iter):
    """Fill ``table`` and ``hv`` in blocks of numpy columns; return the last steps (N,)."""
    n = s.shape[0]
    step = np.empty(n)
    with np.errstate(invalid='ignore', divide='ignore'):
        for lo in range(0, n, BLOCK_ROWS):
            rows = slice(lo, min(lo + BLOCK_ROWS, n))
            h, v, step[rows] = _fk_block(m, s[rows], tol, max_iter)
            _store(m, table, hv, rows, h, v)
        retry = np.flatnonzero(~(step <= tol))
        if retry.size:
            h, v, step[retry] = _fk_continuation(m, s[retry], tol, max_iter)
            _store(m, table, hv, retry, h, v)
    return step


def _store(m, table, hv, rows, h, v):
    """Write the leg components and pose columns of ``rows`` into the FK arrays."""
    for c, col in enumerate(_pose_columns(h, v, m)):
        table[rows, c] = col
    for i in range(3):
        hv[rows, i] = h[i]
        hv[rows, 3 + i] = v[i]


def _fk_result(s, table, hv, step, status, max_iter, limits, h_min):
    """Pack the FK table into an :class:`FKResult` (views); NaN and messages for bad rows."""
    n = s.shape[0]
    angles = np.arctan2(hv[:, 3:], hv[:, :3])
    ok = status == 0
    messages = [''] * n
    if not ok.all():
        for r in np.flatnonzero(~ok):
            messages[r] = fk_message(s[r], hv[r], step[r], int(status[r]), max_iter, limits,
                                     table[r, 20], h_min)
        invalid = (status & INVALID) != 0
        table[invalid] = np.nan
        angles[invalid] = np.nan
    return FKResult(legs=s.copy(), vertices=table[:, :9].reshape(n, 3, 3),
                    centre=table[:, 9:12], frame=table[:, 12:21].reshape(n, 3, 3),
                    focus=table[:, 21:24], leg_angles=angles, status=status, ok=ok,
                    messages=messages)


def _azimuth(k):
    return np.mod(np.arctan2(k[:, 1], k[:, 0]), 2.0 * np.pi)
