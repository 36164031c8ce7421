"""Forward and hybrid inverse kinematics of the 3-RPS machine, batched over poses.

Exactly the model of ``../shared/MODEL.md``. Base frame: origin at the centre
of the base circle, z up; millimetres and radians throughout (degrees only at
the file/CLI boundary).

* :func:`forward` (FK): leg inputs s (N, 3) -> vertices a_i, platform frame
  (c, I, J, K) and focus F. Newton on the three leg angles psi_i with the
  analytic 3x3 Jacobian of the closure equations, vectorised over N.
* :func:`inverse` (hybrid IK): focus height z* and focus axis k* -> leg
  inputs, focus x-y and the table offset. Closed form: with K = k* fixed the
  three leg-plane conditions are linear in (c_x, c_y, cos g, sin g), g the
  platform's rotation about K, leaving one equation ``P cos g + Q sin g = T``.
* :func:`home_legs`: equal leg inputs that put the focus at a given height.

Every row carries a :class:`Status` (bit flags, 0 = OK) and a message; rows
with no solution on the assembly branch hold NaN *and* a nonzero status.

Conventions fixed here (MODEL.md is silent):

* Leg angle psi_i is measured in the leg plane from the outward horizontal
  direction u_i towards +z: a_i = A_i + L_i (cos psi_i u_i + sin psi_i z).
  The assembly branch is: legs lean inwards without crossing the machine axis
  (``-A_i.u_i < L_i cos psi_i < 0``), spherical joints above the base
  (``sin psi_i > 0``) and ``K_z > 0``; checked on every FK and IK row. (Without
  the axis condition, a second mode, every joint past the axis and the platform
  turned by ~180 deg, would also pass.)
* FK starts Newton from the level pose; rows where it fails are retried by
  continuation from equal legs; rows that still fail are ``NOT_CONVERGED``.
* In IK the platform's rotation about K is the root closest to the nominal
  one (I nearest the projection of x onto the platform plane); the other root
  is the platform turned by about 180 deg, which this machine cannot reach.
* ``target_xy=None`` means the target is at the table origin (0, 0).

Examples
--------
>>> res = forward(ParameterSet.nominal(), [800.0, 850.0, 900.0])
>>> np.round(res.focus[0], 4)
array([  85.0204,   54.4414, 1069.4395])
>>> ik = inverse(None, 1015.0, axis_from_tilt_azimuth(np.radians(20.0), 0.0))
>>> np.round(ik.legs[0], 4)
array([741.4017, 811.8765, 811.8765])
"""
import dataclasses
import enum
import functools
import math

import numpy as np

from rps_calib.model.bounds import check_fk_inputs, check_ik_inputs
from rps_calib.model.geometry import BASE_ANGLES, Geometry, MachineLimits
from rps_calib.model.parameters import PARAM_INDEX, PARAM_NAMES, ParameterSet

#: Default convergence tolerance of FK: largest leg-tip step of the last Newton
#: iteration, mm (the error left after it is far smaller: Newton converges quadratically).
FK_TOL = 1e-9

#: Default iteration cap of the FK Newton solver.
FK_MAX_ITER = 50

#: Rows per block in the vectorised FK (keeps the working set in cache).
_CHUNK = 8192

#: Below this many rows FK runs row by row on Python floats (less call overhead).
_SCALAR_ROWS = 16

#: Leg-input steps of the FK continuation fallback (equal legs -> target).
_CONTINUATION_STEPS = 16

#: Tolerance on the norm of an IK axis: |norm - 1| must not exceed it.
AXIS_NORM_TOL = 1e-6


class Status(enum.IntFlag):
    """Per-row outcome of FK and IK, as bit flags (several reasons can combine).

    ``OK`` (0) means the row is valid. Rows flagged ``NOT_CONVERGED``,
    ``NO_SOLUTION`` or ``OFF_BRANCH`` hold NaN geometry; rows flagged only with
    limits (``OUT_OF_STROKE``, ``TILT_LIMIT``, ``TABLE_TRAVEL``) hold the computed
    pose, which the machine cannot reach.
    """

    OK = 0
    #: FK: Newton did not converge (no assembly for these leg inputs, or singular).
    NOT_CONVERGED = 1
    #: IK: no platform pose has this axis and height for this machine.
    NO_SOLUTION = 2
    #: The solution is not on the assembly branch (legs inwards, above base, K_z > 0).
    OFF_BRANCH = 4
    #: A leg input lies outside [stroke_min, stroke_max].
    OUT_OF_STROKE = 8
    #: The tilt of K from z exceeds tilt_max.
    TILT_LIMIT = 16
    #: IK: the table offset exceeds the table travel on x or y.
    TABLE_TRAVEL = 32


#: ``{code: name}`` of the single-bit status codes.
STATUS_NAMES = {int(code): code.name for code in Status.__members__.values()}

_INVALID = int(Status.NOT_CONVERGED | Status.NO_SOLUTION | Status.OFF_BRANCH)


def status_name(code):
    """Return the names of the flags in ``code``, e.g. ``'OUT_OF_STROKE|TILT_LIMIT'``."""
    code = int(code)
    if code == 0:
        return 'OK'
    return '|'.join(name for bit, name in STATUS_NAMES.items() if bit and code & bit)


class KinematicsError(ValueError):
    """Raised where a caller needs every row valid (e.g. Jacobians) and some are not.

    Attributes
    ----------
    status : numpy.ndarray (N,) of int
        Status of every row.
    rows : numpy.ndarray of int
        Indices of the failing rows.
    """

    def __init__(self, message, status, rows):
        super().__init__(message)
        self.status = status
        self.rows = rows


@dataclasses.dataclass(eq=False)
class FKResult:
    """Forward kinematics of N rows; all arrays in the base frame, mm.

    Attributes
    ----------
    legs : (N, 3) leg inputs s_i as given, mm.
    vertices : (N, 3, 3) spherical joint centres; ``vertices[n, i]`` is a_{i+1}.
    centre : (N, 3) platform centre c.
    frame : (N, 3, 3) platform frame, rows I, J, K (unit vectors).
    focus : (N, 3) focus F.
    leg_angles : (N, 3) psi_i, rad (pi/2 < psi < pi on the assembly branch).
    status : (N,) int, :class:`Status` bit flags; 0 = OK.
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
    def axis(self):
        """(N, 3) focus axis K."""
        return self.frame[:, 2]

    @property
    def tilt(self):
        """(N,) tilt of K from z, rad."""
        return np.arccos(np.clip(self.frame[:, 2, 2], -1.0, 1.0))

    @property
    def azimuth(self):
        """(N,) azimuth of K around z from x, rad in [0, 2 pi)."""
        return _azimuth(self.frame[:, 2])


@dataclasses.dataclass(eq=False)
class IKResult:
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

    @property
    def axis(self):
        """(N, 3) focus axis K."""
        return self.frame[:, 2]


# ------------------------------------------------------------------------------------------
# Machine constants
# ------------------------------------------------------------------------------------------
class _Machine:
    """Constants of one (parameters, geometry) pair, as Python floats (internal).

    Pair k joins vertices (k, k+1 mod 3): pairs 12, 23, 31.
    """

    __slots__ = ('A', 'u', 'n', 'dl', 'side', 'alpha', 'beta', 'cos', 'dz', 'k0',
                 'xf', 'yf', 'zfp', 'h_start', 'h_min', 'b', 'rhs', 'w', 'T', 'pinv', 'geometry')

    def __init__(self, p, geometry):
        R = geometry.base_radius
        r = geometry.platform_radius
        ix = PARAM_INDEX
        self.geometry = geometry
        self.A = tuple((R * math.cos(th) + p[ix[f'd{i + 1}x']],
                        R * math.sin(th) + p[ix[f'd{i + 1}y']],
                        p[ix[f'd{i + 1}z']]) for i, th in enumerate(BASE_ANGLES))
        phi = [th + p[ix[f'a{i + 1}']] for i, th in enumerate(BASE_ANGLES)]
        self.u = tuple((math.cos(a), math.sin(a)) for a in phi)
        self.n = tuple((-uy, ux) for ux, uy in self.u)
        self.dl = tuple(p[ix[f'dl{i + 1}']] for i in range(3))
        sq3r = math.sqrt(3.0) * r
        self.side = (sq3r + p[ix['dr12']], sq3r + p[ix['dr23']], sq3r + p[ix['dr31']])
        alpha, beta, cos, dz, k0 = [], [], [], [], []
        for k in range(3):
            i, j = k, (k + 1) % 3
            D = [self.A[i][c] - self.A[j][c] for c in range(3)]
            alpha.append(D[0] * self.u[i][0] + D[1] * self.u[i][1])
            beta.append(D[0] * self.u[j][0] + D[1] * self.u[j][1])
            cos.append(self.u[i][0] * self.u[j][0] + self.u[i][1] * self.u[j][1])
            dz.append(D[2])
            k0.append(0.5 * (D[0] ** 2 + D[1] ** 2 + D[2] ** 2 - self.side[k] ** 2))
        self.alpha, self.beta, self.cos = tuple(alpha), tuple(beta), tuple(cos)
        self.dz, self.k0 = tuple(dz), tuple(k0)
        self.xf, self.yf = p[ix['xf']], p[ix['yf']]
        self.zfp = geometry.focus_offset + p[ix['zf']]
        self.h_start = -(R - r)
        # h_i > h_min: spherical joint i stays on its own side of the machine axis.
        self.h_min = tuple(-(self.A[i][0] * self.u[i][0] + self.A[i][1] * self.u[i][1])
                           for i in range(3))
        # Platform triangle in its own frame (origin c, x along I): from the side lengths.
        d12, d23, d31 = self.side
        p3x = (d12 ** 2 + d31 ** 2 - d23 ** 2) / (2.0 * d12)
        p3y = math.sqrt(max(d31 ** 2 - p3x ** 2, 0.0))
        pts = [(0.0, 0.0), (d12, 0.0), (p3x, p3y)]
        gx, gy = sum(q[0] for q in pts) / 3.0, sum(q[1] for q in pts) / 3.0
        rot = math.atan2(pts[0][1] - gy, pts[0][0] - gx)
        cr, sr = math.cos(rot), math.sin(rot)
        self.b = tuple(((q[0] - gx) * cr + (q[1] - gy) * sr,
                        -(q[0] - gx) * sr + (q[1] - gy) * cr) for q in pts)
        # Leg-plane conditions n_i . (a_i - A_i) = 0; w is the left null vector of [n_i].
        self.rhs = tuple(self.A[i][0] * self.n[i][0] + self.A[i][1] * self.n[i][1]
                         for i in range(3))
        nx = np.array([q[0] for q in self.n])
        ny = np.array([q[1] for q in self.n])
        self.w = tuple(float(x) for x in np.cross(nx, ny))
        self.T = sum(wi * ri for wi, ri in zip(self.w, self.rhs))
        self.pinv = np.linalg.pinv(np.stack([nx, ny], axis=1)).tolist()


@functools.lru_cache(maxsize=64)
def _machine_cached(values_bytes, geometry):
    return _Machine(np.frombuffer(values_bytes).tolist(), geometry)


def _params_vector(params):
    """Return the (21,) float vector of ``params`` (ParameterSet, array or None)."""
    if params is None:
        return np.zeros(len(PARAM_NAMES))
    if isinstance(params, ParameterSet):
        return params.values
    vec = np.asarray(params, dtype=float)
    if vec.shape != (len(PARAM_NAMES),):
        raise ValueError(
            f'params: expected a ParameterSet or a ({len(PARAM_NAMES)},) vector, '
            f'got shape {vec.shape}')
    if not np.isfinite(vec).all():
        i = int(np.flatnonzero(~np.isfinite(vec))[0])
        raise ValueError(f'params: {PARAM_NAMES[i]} is {vec[i]}, must be finite')
    return vec


def machine(params, geometry=Geometry()):
    """Return the internal constants for ``params`` (ParameterSet, (21,) vector or None).

    Cached; exposed so that tight loops (e.g. identification) can validate once.
    """
    if not isinstance(geometry, Geometry):
        raise ValueError(f'geometry: expected a Geometry, got {type(geometry).__name__}')
    vec = np.ascontiguousarray(_params_vector(params), dtype=float)
    return _machine_cached(vec.tobytes(), geometry)


# ------------------------------------------------------------------------------------------
# FK kernels: written once for Python floats and for numpy columns alike
# ------------------------------------------------------------------------------------------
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


# ------------------------------------------------------------------------------------------
# Input checks
# ------------------------------------------------------------------------------------------
def _as_rows(value, name, width):
    """Return ``value`` as a finite float array (N, width); (width,) becomes (1, width)."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f'{name}: expected numbers, got {value!r}') from exc
    if arr.ndim == 1 and arr.shape[0] == width:
        arr = arr.reshape(1, width)
    if arr.ndim != 2 or arr.shape[1] != width:
        raise ValueError(f'{name}: expected shape (N, {width}) or ({width},), got {arr.shape}')
    finite = np.isfinite(arr)
    if not finite.all():
        r, c = np.argwhere(~finite)[0]
        raise ValueError(f'{name}[{r}, {c}] is {arr[r, c]}: values must be finite')
    return arr


def _as_column(value, name):
    """Return ``value`` as a finite float array (N,); a scalar becomes (1,)."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f'{name}: expected numbers, got {value!r}') from exc
    arr = arr.reshape(1) if arr.ndim == 0 else arr
    if arr.ndim != 1:
        raise ValueError(f'{name}: expected a scalar or shape (N,), got {arr.shape}')
    finite = np.isfinite(arr)
    if not finite.all():
        r = int(np.flatnonzero(~finite)[0])
        raise ValueError(f'{name}[{r}] is {arr[r]}: values must be finite')
    return arr


def _azimuth(k):
    return np.mod(np.arctan2(k[:, 1], k[:, 0]), 2.0 * np.pi)


# ------------------------------------------------------------------------------------------
# Forward kinematics
# ------------------------------------------------------------------------------------------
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
    check_fk_inputs(params, legs)
    m = machine(params, geometry)
    s = _as_rows(legs, 'legs', 3)
    return _forward(m, s, limits, tol, max_iter)


def _forward(m, s, limits=None, tol=FK_TOL, max_iter=FK_MAX_ITER):
    """FK on validated inputs: ``m`` from :func:`machine`, ``s`` float (N, 3)."""
    n = s.shape[0]
    table = np.empty((n, 24))   # vertices (9), centre, I, J, K, focus (3 each)
    hv = np.empty((n, 6))       # h_i = L_i cos psi_i, then v_i = L_i sin psi_i
    step = np.empty(n)
    if n < _SCALAR_ROWS:
        codes = []
        for r, row in enumerate(s.tolist()):
            h, v, step[r] = _fk_scalar(m, row, tol, max_iter)
            if not step[r] <= tol:
                hc, vc, sc = _fk_continuation(m, s[r:r + 1], tol, max_iter)
                h, v, step[r] = [x[0] for x in hc], [x[0] for x in vc], sc[0]
            hv[r] = h + v
            pose = _pose_columns(h, v, m)
            table[r] = pose
            codes.append(_row_status(row, h, v, pose[20], step[r], tol, limits, m.h_min))
        status = np.array(codes, dtype=int)
        return _fk_result(s, table, hv, step, status, max_iter, limits, m.h_min)
    status = np.empty(n, dtype=int)
    with np.errstate(invalid='ignore', divide='ignore'):
        for lo in range(0, n, _CHUNK):
            rows = slice(lo, min(lo + _CHUNK, n))
            h, v, step[rows] = _fk_block(m, s[rows], tol, max_iter)
            _store_block(m, table, hv, status, rows, h, v, step[rows], tol)
        retry = np.flatnonzero(~(step <= tol))
        if retry.size:
            h, v, step[retry] = _fk_continuation(m, s[retry], tol, max_iter)
            _store_block(m, table, hv, status, retry, h, v, step[retry], tol)
        if limits is not None:
            _add_limit_status(status, s, table[:, 20], limits)
    return _fk_result(s, table, hv, step, status, max_iter, limits, m.h_min)


def _store_block(m, table, hv, status, rows, h, v, step, tol):
    """Write leg components, pose columns and branch status of ``rows`` into the FK arrays.

    Status here is ``NOT_CONVERGED``, ``OFF_BRANCH`` (see :func:`_on_branch`) or 0.
    """
    cols = _pose_columns(h, v, m)
    for c, col in enumerate(cols):
        table[rows, c] = col
    on_branch = cols[20] > 0.0
    for i in range(3):
        hv[rows, i] = h[i]
        hv[rows, 3 + i] = v[i]
        on_branch &= (h[i] < 0.0) & (h[i] > m.h_min[i]) & (v[i] > 0.0)
    status[rows] = np.where(step <= tol, np.where(on_branch, 0, int(Status.OFF_BRANCH)),
                            int(Status.NOT_CONVERGED))


def _row_status(s, h, v, kz, step, tol, limits, h_min):
    """:class:`Status` code of one FK row (Python floats), as :func:`_store_block` and
    :func:`_add_limit_status` give it for a block."""
    if not step <= tol:
        code = Status.NOT_CONVERGED
    elif not (max(h) < 0.0 and min(v) > 0.0 and kz > 0.0
              and h[0] > h_min[0] and h[1] > h_min[1] and h[2] > h_min[2]):
        code = Status.OFF_BRANCH
    else:
        code = Status.OK
        if limits is not None and kz < math.cos(limits.tilt_max):
            code |= Status.TILT_LIMIT
    if limits is not None and (min(s) < limits.stroke_min or max(s) > limits.stroke_max):
        code |= Status.OUT_OF_STROKE
    return int(code)


def _on_branch(hv, kz, h_min):
    """(N,) bool: legs lean inwards without crossing the machine axis, joints above
    the base, platform normal up."""
    h, v = hv[:, :3], hv[:, 3:]
    return ((h.max(axis=1) < 0.0) & (v.min(axis=1) > 0.0) & (kz > 0.0)
            & (h > np.array(h_min)).all(axis=1))


def _add_limit_status(status, s, kz, limits):
    """Add ``OUT_OF_STROKE`` (every row) and ``TILT_LIMIT`` (valid rows) to ``status``."""
    valid = status == 0
    stroke = (s.min(axis=1) < limits.stroke_min) | (s.max(axis=1) > limits.stroke_max)
    status |= np.where(stroke, int(Status.OUT_OF_STROKE), 0)
    status |= np.where(valid & (kz < math.cos(limits.tilt_max)), int(Status.TILT_LIMIT), 0)


def _fk_result(s, table, hv, step, status, max_iter, limits, h_min):
    """Pack the FK table into an :class:`FKResult` (views); NaN and messages for bad rows."""
    n = s.shape[0]
    angles = np.arctan2(hv[:, 3:], hv[:, :3])
    ok = status == 0
    messages = [''] * n
    if not ok.all():
        for r in np.flatnonzero(~ok):
            messages[r] = _fk_message(s[r], hv[r], step[r], int(status[r]), max_iter, limits,
                                      table[r, 20], h_min)
        invalid = (status & _INVALID) != 0
        table[invalid] = np.nan
        angles[invalid] = np.nan
    return FKResult(legs=s.copy(), vertices=table[:, :9].reshape(n, 3, 3),
                    centre=table[:, 9:12], frame=table[:, 12:21].reshape(n, 3, 3),
                    focus=table[:, 21:24], leg_angles=angles, status=status, ok=ok,
                    messages=messages)


def _stroke_message(s, limits):
    parts = []
    for i, si in enumerate(s):
        if si < limits.stroke_min:
            parts.append(f'leg {i + 1} input {si:.4f} mm below stroke_min '
                         f'{limits.stroke_min:g} mm')
        elif si > limits.stroke_max:
            parts.append(f'leg {i + 1} input {si:.4f} mm above stroke_max '
                         f'{limits.stroke_max:g} mm')
    return parts


def _branch_message(h, v, kz, h_min):
    parts = []
    for i in range(3):
        if not h[i] < 0.0:
            parts.append(f'leg {i + 1} leans outwards')
        elif not h[i] > h_min[i]:
            parts.append(f'spherical joint {i + 1} crossed the machine axis')
        if not v[i] > 0.0:
            parts.append(f'spherical joint {i + 1} is not above the base')
    if not kz > 0.0:
        parts.append('platform normal K points down')
    return ('off the assembly branch (legs lean inwards without crossing the axis, platform '
            'above the base, K_z > 0): ' + ', '.join(parts))


def _fk_message(s, hv, step, status, max_iter, limits, kz, h_min):
    parts = []
    if status & Status.NOT_CONVERGED:
        parts.append(f'no assembly found on the machine branch: Newton on the leg angles did '
                     f'not converge within {max_iter} iterations, neither from the level pose '
                     f'nor along a path from equal legs (last step {step:.3g} mm)')
    if status & Status.OFF_BRANCH:
        parts.append(_branch_message(hv[:3], hv[3:], kz, h_min))
    if status & Status.OUT_OF_STROKE:
        parts.extend(_stroke_message(s, limits))
    if status & Status.TILT_LIMIT:
        parts.append(f'tilt {math.degrees(math.acos(min(kz, 1.0))):.4f} deg exceeds '
                     f'tilt_max {math.degrees(limits.tilt_max):.4f} deg')
    return '; '.join(parts)


# ------------------------------------------------------------------------------------------
# Hybrid inverse kinematics
# ------------------------------------------------------------------------------------------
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
    check_ik_inputs(params, height, axis, target_xy)
    m = machine(params, geometry)
    z = _as_column(height, 'height')
    k = _as_rows(axis, 'axis', 3)
    norm = np.sqrt((k * k).sum(axis=1))
    bad = np.abs(norm - 1.0) > AXIS_NORM_TOL
    if bad.any():
        r = int(np.flatnonzero(bad)[0])
        raise ValueError(f'axis[{r}] has norm {norm[r]:.9g}: expected a unit vector '
                         f'(|norm - 1| <= {AXIS_NORM_TOL:g})')
    k = k / norm[:, None]
    xy = np.zeros((1, 2)) if target_xy is None else _as_rows(target_xy, 'target_xy', 2)
    sizes = {len(z), len(k), len(xy)} - {1}
    if len(sizes) > 1:
        raise ValueError(f'height, axis and target_xy have different row counts: '
                         f'{len(z)}, {len(k)}, {len(xy)}')
    n = sizes.pop() if sizes else 1
    z, k, xy = (np.broadcast_to(a, (n,) + a.shape[1:]) for a in (z, k, xy))
    return _inverse(m, z, k, xy, limits)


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


def _inverse(m, z, k, xy, limits):
    """IK on validated inputs: z (N,), unit k (N, 3), xy (N, 2); limits or None."""
    n = z.shape[0]
    table = np.empty((n, 27))
    hv = np.empty((n, 6))
    with np.errstate(invalid='ignore', divide='ignore'):
        for lo in range(0, n, _CHUNK):
            hi = min(lo + _CHUNK, n)
            table[lo:hi], hv[lo:hi] = _ik_block(m, z[lo:hi], k[lo:hi])
        kz = k[:, 2]
        legs, focus = table[:, :3], table[:, 3:6]
        solvable = np.isfinite(table[:, :6]).all(axis=1)
        on_branch = _on_branch(hv, kz, m.h_min)
    status = np.where(solvable, np.where(on_branch, 0, int(Status.OFF_BRANCH)),
                      int(Status.NO_SOLUTION))
    valid = status == 0
    offset = focus[:, :2] - xy
    if limits is not None:
        stroke = (legs.min(axis=1) < limits.stroke_min) | (legs.max(axis=1) > limits.stroke_max)
        status |= np.where(valid & stroke, int(Status.OUT_OF_STROKE), 0)
        status |= np.where(kz < math.cos(limits.tilt_max), int(Status.TILT_LIMIT), 0)
        table_bad = valid & (np.abs(offset) > limits.table_travel).any(axis=1)
        status |= np.where(table_bad, int(Status.TABLE_TRAVEL), 0)
    angles = np.arctan2(hv[:, 3:], hv[:, :3])
    ok = status == 0
    messages = [''] * n
    if not ok.all():
        for r in np.flatnonzero(~ok):
            messages[r] = _ik_message(legs[r], offset[r], hv[r], kz[r], int(status[r]),
                                      limits, m.h_min)
        table[~valid] = np.nan
        offset[~valid] = np.nan
        angles[~valid] = np.nan
    return IKResult(legs=legs, focus=focus, table_offset=offset,
                    vertices=table[:, 6:15].reshape(n, 3, 3), centre=table[:, 15:18],
                    frame=table[:, 18:27].reshape(n, 3, 3), leg_angles=angles, status=status,
                    ok=ok, messages=messages)


def _ik_message(legs, offset, hv, kz, status, limits, h_min):
    parts = []
    if status & Status.NO_SOLUTION:
        parts.append('no platform pose of this machine has this focus axis')
    if status & Status.OFF_BRANCH:
        parts.append(_branch_message(hv[:3], hv[3:], kz, h_min))
    if status & Status.OUT_OF_STROKE:
        parts.extend(_stroke_message(legs, limits))
    if status & Status.TILT_LIMIT:
        parts.append(f'tilt {math.degrees(math.acos(max(min(kz, 1.0), -1.0))):.4f} deg '
                     f'exceeds tilt_max {math.degrees(limits.tilt_max):.4f} deg')
    if status & Status.TABLE_TRAVEL:
        for q, name in enumerate('xy'):
            if abs(offset[q]) > limits.table_travel:
                parts.append(f'table offset {name} {offset[q]:.4f} mm exceeds travel '
                             f'±{limits.table_travel:g} mm')
    return '; '.join(parts)


# ------------------------------------------------------------------------------------------
# Home pose
# ------------------------------------------------------------------------------------------
def home_legs(params, height, geometry=Geometry(), *, tol=FK_TOL, max_iter=FK_MAX_ITER):
    """Equal leg inputs s (3,) that put the focus at ``height`` (mm): the home pose.

    The platform is level only on a nominal machine. Solved by Newton on the common
    leg input with dF_z/ds from implicit differentiation, to |F_z - height| <= tol.

    Raises
    ------
    KinematicsError
        If no equal-leg assembly reaches ``height``.
    """
    from rps_calib.model.jacobians import _focus_jacobians

    check_ik_inputs(params, height)
    m = machine(params, geometry)
    z = float(_as_column(height, 'height')[0]) if np.ndim(height) == 0 else None
    if z is None:
        raise ValueError(f'height: expected a scalar, got shape {np.shape(height)}')
    start = _inverse(m, np.array([z]), np.array([[0.0, 0.0, 1.0]]), np.zeros((1, 2)), None)
    s = float(start.legs[0].mean())
    for _ in range(max_iter):
        if not math.isfinite(s):
            break
        try:
            F, dF_ds, _ = _focus_jacobians(m, np.array([[s, s, s]]), want_params=False)
        except KinematicsError:
            break
        err = F[0, 2] - z
        s -= err / dF_ds[0, 2].sum()
        if abs(err) <= tol:
            return np.array([s, s, s])
    raise KinematicsError(f'home_legs: no equal-leg pose puts the focus at height {z} mm',
                          np.array([int(Status.NOT_CONVERGED)]), np.array([0]))
