"""Jacobians of the focus with respect to the leg inputs and the 21 error parameters.

Implicit differentiation of the closure equations (MODEL.md): with the leg
angles psi solving ``g(psi, s, p) = 0``, ``dpsi/dx = -(dg/dpsi)^-1 dg/dx`` for
every input x (three legs, 21 parameters), and the vertices move by
``da_i/dx = (da_i/dx)|psi + t_i dpsi_i/dx`` with ``t_i = da_i/dpsi_i``. The
focus follows through the analytic derivative of the platform frame
``K = unit((a2 - a1) x (a3 - a1))``, ``I = unit(a1 - c)``, ``J = K x I``.

Units are vector units: mm per mm, and mm per rad for ``a1 a2 a3``.

Examples
--------
>>> F, dF_ds, dF_dp = focus_jacobians(None, [[800.0, 850.0, 900.0]])
>>> dF_ds.shape, dF_dp.shape
((1, 3, 3), (1, 3, 21))
"""
import numpy as np

from rps_calib.geometry import Geometry
from rps_calib.kinematics import KinematicsError, _as_rows, _forward, machine, status_name
from rps_calib.parameters import PARAM_INDEX, PARAM_NAMES

_NP = len(PARAM_NAMES)
#: Columns of the internal input vector x: legs s1 s2 s3 first, then the 21 parameters.
_COL_D = 3 + PARAM_INDEX['d1x']
_COL_DR = 3 + PARAM_INDEX['dr12']
_COL_DL = 3 + PARAM_INDEX['dl1']
_COL_A = 3 + PARAM_INDEX['a1']
_COL_F = 3 + PARAM_INDEX['xf']
_NEXT = [1, 2, 0]


def _skew(v):
    """(N, 3) -> (N, 3, 3) matrices with ``skew(v) @ x = v x x``."""
    z = np.zeros(v.shape[0])
    x, y, w = v[:, 0], v[:, 1], v[:, 2]
    return np.stack([np.stack([z, -w, y], 1), np.stack([w, z, -x], 1),
                     np.stack([-y, x, z], 1)], 1)


def _outer(a, b):
    return a[:, :, None] * b[:, None, :]


def focus_jacobians(params, legs, geometry=Geometry()):
    """Focus and its Jacobians with respect to the leg inputs and the parameters.

    Parameters
    ----------
    params : ParameterSet, array (21,) in vector units (mm, rad), or None (nominal)
    legs : array_like (N, 3) or (3,)
        Leg inputs, mm.
    geometry : Geometry

    Returns
    -------
    F : (N, 3) focus in the base frame, mm.
    dF_dlegs : (N, 3, 3) ``dF_dlegs[n, :, i] = dF/ds_i``, mm/mm.
    dF_dparams : (N, 3, 21) ``dF/dp_j`` in :data:`~rps_calib.parameters.PARAM_NAMES`
        order, mm/mm and mm/rad.

    Raises
    ------
    ValueError
        Invalid inputs.
    KinematicsError
        Some rows have no assembly on the machine's branch (no Jacobian there).
    """
    m = machine(params, geometry)
    s = _as_rows(legs, 'legs', 3)
    return _focus_jacobians(m, s)


def _focus_jacobians(m, s, want_params=True):
    """:func:`focus_jacobians` on validated inputs (``m`` from ``machine``)."""
    fk = _forward(m, s)
    if not fk.ok.all():
        rows = np.flatnonzero(~fk.ok)
        r = rows[0]
        raise KinematicsError(
            f'focus_jacobians: {len(rows)} of {len(s)} rows have no valid pose, e.g. row '
            f'{r} legs {s[r].tolist()}: {status_name(fk.status[r])}: {fk.messages[r]}',
            fk.status, rows)
    n = s.shape[0]
    ncol = 3 + _NP if want_params else 3
    a = fk.vertices                                       # (N, 3 vertices, 3)
    A = np.array(m.A)                                     # (3, 3)
    u = np.array([(ux, uy, 0.0) for ux, uy in m.u])       # (3, 3) outward leg directions
    nrm = np.array([(nx, ny, 0.0) for nx, ny in m.n])     # (3, 3) = du_i/da_i
    leg = a - A                                           # (N, 3, 3)
    h = (leg * u).sum(axis=2)                             # (N, 3)
    v = leg[:, :, 2]
    L = np.sqrt((leg * leg).sum(axis=2))
    e = leg / L[:, :, None]                               # unit leg directions
    t = -v[:, :, None] * u + h[:, :, None] * np.array([0.0, 0.0, 1.0])  # da_i/dpsi_i

    # Explicit vertex derivatives (psi fixed): Dx[n, i, c, col].
    Dx = np.zeros((n, 3, 3, ncol))
    for i in range(3):
        Dx[:, i, :, i] = e[:, i]
        if want_params:
            Dx[:, i, :, _COL_DL + i] = e[:, i]
            Dx[:, i, :, _COL_A + i] = h[:, i, None] * nrm[i]
            for c in range(3):
                Dx[:, i, c, _COL_D + 3 * i + c] = 1.0

    # Closure g_k = (|a_i - a_j|^2 - d_k^2) / 2 for pairs k = (i, i+1).
    E = a - a[:, _NEXT]                                   # (N, 3 pairs, 3)
    G = np.zeros((n, 3, 3))
    for k in range(3):
        j = _NEXT[k]
        G[:, k, k] = (E[:, k] * t[:, k]).sum(axis=1)
        G[:, k, j] = -(E[:, k] * t[:, j]).sum(axis=1)
    Gx = np.einsum('nkc,nkcx->nkx', E, Dx - Dx[:, _NEXT])
    if want_params:
        for k in range(3):
            Gx[:, k, _COL_DR + k] -= m.side[k]
    dpsi = -np.linalg.solve(G, Gx)                        # (N, 3, ncol)
    Da = Dx + t[:, :, :, None] * dpsi[:, :, None, :]      # total vertex derivatives

    # Focus derivative through the platform frame.
    I, J, K = fk.frame[:, 0], fk.frame[:, 1], fk.frame[:, 2]
    c = fk.centre
    normal = np.cross(a[:, 1] - a[:, 0], a[:, 2] - a[:, 0])
    n_len = np.sqrt((normal * normal).sum(axis=1))[:, None, None]
    m_len = np.sqrt(((a[:, 0] - c) ** 2).sum(axis=1))[:, None, None]
    eye = np.eye(3)
    MI = (m.xf * (eye - _outer(I, I)) + m.yf * (_skew(K) - _outer(J, I))) / m_len
    MK = (m.zfp * (eye - _outer(K, K)) - m.yf * (_skew(I) + _outer(J, K))) / n_len
    mu = (2.0 / 3.0, -1.0 / 3.0, -1.0 / 3.0)
    dF = np.zeros((n, 3, ncol))
    for i in range(3):
        b = a[:, _NEXT[i]] - a[:, _NEXT[_NEXT[i]]]
        dF_da = eye / 3.0 + mu[i] * MI - MK @ _skew(b)
        dF += dF_da @ Da[:, i]
    if want_params:
        dF[:, :, _COL_F] += I
        dF[:, :, _COL_F + 1] += J
        dF[:, :, _COL_F + 2] += K
    return fk.focus, dF[:, :, :3], dF[:, :, 3:]
