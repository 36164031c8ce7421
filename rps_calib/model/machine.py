"""Machine setup: one (parameters, geometry) pair as the constants FK and IK use,
and the validation of the array inputs.

:func:`machine` turns a :class:`~rps_calib.model.parameters.ParameterSet` (or a
(21,) vector in vector units, mm and rad, or None for nominal) and a
:class:`~rps_calib.model.geometry.Geometry` into cached constants: base joints
A_i, leg-plane directions u_i and normals n_i, the platform triangle, the focus
offset. Base frame and conventions of ``docs/model.md``.
"""
import functools
import math

import numpy as np

from rps_calib.model.geometry import BASE_ANGLES, Geometry
from rps_calib.model.parameters import PARAM_INDEX, PARAM_NAMES, ParameterSet

#: Rows per block in the vectorised FK and IK (keeps the working set in cache).
BLOCK_ROWS = 8192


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


def as_rows(value, name, width):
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


def as_column(value, name):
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
