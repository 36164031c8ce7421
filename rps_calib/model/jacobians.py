"""Jacobians of the focus with respect to the leg inputs and the 21 error parameters.

Implicit differentiation of the closure equations (``docs/model.md``): with the leg
angles psi solving ``g(psi, s, p) = 0``, ``dpsi/dx = -(dg/dpsi)^-1 dg/dx`` for
every input x (three legs, 21 parameters), and the vertices move by
``da_i/dx = (da_i/dx)|psi + t_i dpsi_i/dx`` with ``t_i = da_i/dpsi_i``. The
focus follows through the analytic derivative of the platform frame
``K = unit((a2 - a1) x (a3 - a1))``, ``I = unit(a1 - c)``, ``J = K x I``.
In adjoint form: ``W = (dF/dpsi) (dg/dpsi)^-1`` once per pose, then every column
is a 3x3 product (vertex offsets, leg lengths, axis angles) or a column of W
(platform sides).

Units are vector units: mm per mm, and mm per rad for ``a1 a2 a3``.

Examples
--------
>>> F, dF_ds, dF_dp = focus_jacobians(None, [[800.0, 850.0, 900.0]])
>>> dF_ds.shape, dF_dp.shape
((1, 3, 3), (1, 3, 21))
"""
import numpy as np

from rps_calib.model.bounds import check_fk_inputs
from rps_calib.model.geometry import Geometry
from rps_calib.model.forward_kinematics import forward_rows
from rps_calib.model.machine import as_rows, machine
from rps_calib.model.parameters import PARAM_INDEX, PARAM_NAMES, check_params
from rps_calib.model.status import KinematicsError, status_name

_NP = len(PARAM_NAMES)
_NEXT = [1, 2, 0]
_DR_NAMES = ('dr12', 'dr23', 'dr31')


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
    dF_dparams : (N, 3, 21) ``dF/dp_j`` in :data:`~rps_calib.model.parameters.PARAM_NAMES`
        order, mm/mm and mm/rad.

    Raises
    ------
    ValueError
        Invalid inputs (BoundsError: beyond their physical bounds).
    KinematicsError
        Some rows have no assembly on the machine's branch (no Jacobian there).
    """
    check_params(params)
    check_fk_inputs(legs)
    m = machine(params, geometry)
    s = as_rows(legs, 'legs', 3)
    return focus_jacobians_rows(m, s)


def focus_jacobians_rows(m, s, want_params=True):
    """:func:`focus_jacobians` on validated inputs (``m`` from ``machine``); with
    ``want_params=False`` the third result is None."""
    fk = forward_rows(m, s)
    if not fk.ok.all():
        rows = np.flatnonzero(~fk.ok)
        r = rows[0]
        raise KinematicsError(
            f'focus_jacobians: {len(rows)} of {len(s)} rows have no valid pose, e.g. row '
            f'{r} legs {s[r].tolist()}: {status_name(fk.status[r])}: {fk.messages[r]}',
            fk.status, rows)
    n = s.shape[0]
    a = fk.vertices                                       # (N, 3 vertices, 3)
    A = np.array(m.A)                                     # (3, 3)
    u = np.array([(ux, uy, 0.0) for ux, uy in m.u])       # (3, 3) outward leg directions
    leg = a - A                                           # (N, 3, 3)
    h = (leg * u).sum(axis=2)                             # (N, 3) horizontal leg components
    v = leg[:, :, 2]
    e = leg / np.sqrt((leg * leg).sum(axis=2))[:, :, None]   # unit leg directions
    t = -v[:, :, None] * u                                # t_i = da_i/dpsi_i
    t[:, :, 2] += h

    # dF/da_i through c, I = unit(a1 - c), K = unit(n), J = K x I, n = sum a_i x a_i+1.
    I, J, K = fk.frame[:, 0], fk.frame[:, 1], fk.frame[:, 2]
    normal = np.cross(a[:, 1] - a[:, 0], a[:, 2] - a[:, 0])
    n_len = np.sqrt((normal * normal).sum(axis=1))[:, None, None]
    m_len = np.sqrt(((a[:, 0] - fk.centre) ** 2).sum(axis=1))[:, None, None]
    eye = np.eye(3)
    MI = (m.xf * (eye - _outer(I, I)) + m.yf * (_skew(K) - _outer(J, I))) / m_len
    MK = (m.zfp * (eye - _outer(K, K)) - m.yf * (_skew(I) + _outer(J, K))) / n_len
    mu = (2.0 / 3.0, -1.0 / 3.0, -1.0 / 3.0)
    # dn/da_i x = x x b_i = -[b_i]x x, and the rows of MK [b_i]x are MK[r] x b_i.
    M = [eye / 3.0 + mu[i] * MI
         - np.cross(MK, (a[:, _NEXT[i]] - a[:, _NEXT[_NEXT[i]]])[:, None, :]) for i in range(3)]

    # Closure g_k = (|a_i - a_j|^2 - d_k^2) / 2, pair k = (k, k+1): dg/dpsi = G (cyclic).
    E = a - a[:, _NEXT]                                   # (N, 3 pairs, 3)
    p = (E * t).sum(axis=2)                               # G[k, k]
    q = -(E * t[:, _NEXT]).sum(axis=2)                    # G[k, k+1]
    p0, p1, p2 = p.T
    q0, q1, q2 = q.T
    inv_det = 1.0 / (p0 * p1 * p2 + q0 * q1 * q2)
    G_inv = np.stack([np.stack([p1 * p2, -q0 * p2, q0 * q1], 1),
                      np.stack([q1 * q2, p0 * p2, -p0 * q1], 1),
                      np.stack([-p1 * q2, q0 * q2, p0 * p1], 1)], 1) * inv_det[:, None, None]
    # W = (dF/dpsi) G^-1: the focus response to a unit closure violation of each pair.
    F_psi = np.stack([np.einsum('nrc,nc->nr', M[i], t[:, i]) for i in range(3)], axis=2)
    W = np.einsum('nri,nik->nrk', F_psi, G_inv)
    # Total sensitivity of F to an explicit move of vertex i (psi adjusting):
    # N_i = M_i - W_i E_i^T + W_{i-1} E_{i-1}^T  (vertex i is first in pair i, second in i-1).
    N = [M[i] - _outer(W[:, :, i], E[:, i]) + _outer(W[:, :, i - 1], E[:, i - 1])
         for i in range(3)]

    dF_ds = np.stack([np.einsum('nrc,nc->nr', N[i], e[:, i]) for i in range(3)], axis=2)
    if not want_params:
        return fk.focus, dF_ds, None
    dF_dp = np.empty((n, 3, _NP))
    nrm = [np.array([nx, ny, 0.0]) for nx, ny in m.n]     # du_i/da_i
    for i in range(3):
        dF_dp[:, :, PARAM_INDEX[f'd{i + 1}x']:PARAM_INDEX[f'd{i + 1}z'] + 1] = N[i]
        dF_dp[:, :, PARAM_INDEX[f'dl{i + 1}']] = dF_ds[:, :, i]
        dF_dp[:, :, PARAM_INDEX[f'a{i + 1}']] = h[:, i, None] * (N[i] @ nrm[i])
        dF_dp[:, :, PARAM_INDEX[_DR_NAMES[i]]] = W[:, :, i] * m.side[i]
    dF_dp[:, :, PARAM_INDEX['xf']] = I
    dF_dp[:, :, PARAM_INDEX['yf']] = J
    dF_dp[:, :, PARAM_INDEX['zf']] = K
    return fk.focus, dF_ds, dF_dp
