"""The residual problem of the identification: the record model's residuals and Jacobian.

Record model (``docs/model.md``), for a ``pose`` row k of plane h with home row
s_home(k) (the last ``home`` row of that plane above it):

    x_k = F_x(p; s_k) - F_x(p; s_home(k)),   y_k = F_y(p; s_k) - F_y(p; s_home(k)),
    F_z(p; s_k) = h.

The probe *touches* the plane, so F_z = h is a constraint of every row,
``home`` rows included (F_z(p; s_home) = h): these z residuals fix the
absolute height that the table offsets, being differences, cannot see. The
least-squares residual vector is

    r = [ x̂ - x (poses), ŷ - y (poses), w (F_z - h) (all rows) ]

in mm, with ``w = z_weight`` (the x/y alignment noise over the contact error
of the probe; default 10, i.e. the ball contact is trusted to 1/10 of the
table alignment). The Jacobian is analytic, from
:func:`rps_calib.model.jacobians.focus_jacobians`.
"""
import numpy as np

from rps_calib.model.jacobians import focus_jacobians
from rps_calib.model.kinematics import KinematicsError, forward
from rps_calib.model.parameters import TOLERANCES

#: Residual value standing in for a record the model cannot assemble, mm.
INFEASIBLE_RESIDUAL = 1e3


class ResidualProblem:
    """Residuals and Jacobian of the record model for one measurement set.

    The unknowns are ``delta``, the change of the ``free`` parameters (indices into
    :data:`~rps_calib.model.parameters.PARAM_NAMES`) from the ``base`` vector.
    """

    def __init__(self, records, base, free, z_weight, geometry):
        self.legs = records.legs
        self.plane = records.plane_z
        self.pose = np.flatnonzero(records.is_pose)
        self.home = records.home_index[self.pose]
        self.xy = records.table_xy[self.pose]
        self.base = np.asarray(base, dtype=float)
        self.free = np.asarray(free)
        self.z_weight = float(z_weight)
        self.geometry = geometry
        self._cache = {}
        self._svd = {}

    @property
    def n_residuals(self):
        """Length of the residual vector: x and y per pose row, z per row."""
        return 2 * self.pose.size + self.legs.shape[0]

    def vector(self, delta):
        """Full parameter vector for a change ``delta`` of the free parameters."""
        out = self.base.copy()
        out[self.free] += delta
        return out

    def _stack(self, focus):
        n = self.pose.size
        r = np.empty(self.n_residuals)
        r[:n] = focus[self.pose, 0] - focus[self.home, 0] - self.xy[:, 0]
        r[n:2 * n] = focus[self.pose, 1] - focus[self.home, 1] - self.xy[:, 1]
        r[2 * n:] = self.z_weight * (focus[:, 2] - self.plane)
        return r

    def residuals(self, delta):
        """Residual vector (weighted, mm); FK only (for finite differences)."""
        fk = forward(self.vector(delta), self.legs, geometry=self.geometry)
        if not np.all(fk.ok):
            return np.full(self.n_residuals, INFEASIBLE_RESIDUAL)
        return self._stack(np.asarray(fk.focus))

    def evaluate(self, delta):
        """(residuals, Jacobian w.r.t. the free parameters) with one FK + Jacobian call.

        The last few evaluations are cached (the optimiser asks for the
        residuals and then the Jacobian of the same point; fits restart where
        the previous one ended).
        """
        key = np.asarray(delta, dtype=float)
        token = key.tobytes()
        if token in self._cache:
            return self._cache[token]
        try:
            focus, _, d_params = focus_jacobians(self.vector(key), self.legs,
                                                 geometry=self.geometry)
        except KinematicsError:
            focus = None
        if focus is None:
            r = np.full(self.n_residuals, INFEASIBLE_RESIDUAL)
            jac = np.zeros((self.n_residuals, self.free.size))
        else:
            r = self._stack(focus)
            d = np.asarray(d_params)[:, :, self.free]
            n = self.pose.size
            jac = np.empty((self.n_residuals, self.free.size))
            jac[:n] = d[self.pose, 0] - d[self.home, 0]
            jac[n:2 * n] = d[self.pose, 1] - d[self.home, 1]
            jac[2 * n:] = self.z_weight * d[:, 2]
        if len(self._cache) >= 4:
            self._cache.pop(next(iter(self._cache)))
        self._cache[token] = (r, jac)
        return r, jac

    def scaled_svd(self, delta):
        """SVD (U, s, Vt) of the tolerance-scaled Jacobian at ``delta``, computed once per point.

        Columns scaled by the tolerance bands (so mm and rad compare): a
        direction of Vt is a move of the free parameters in tolerance bands.
        """
        token = np.asarray(delta, dtype=float).tobytes()
        if token not in self._svd:
            _, jac = self.evaluate(delta)
            if len(self._svd) >= 2:
                self._svd.pop(next(iter(self._svd)))
            self._svd[token] = np.linalg.svd(jac * TOLERANCES[self.free], full_matrices=False)
        return self._svd[token]

    def feasible(self, delta):
        """True when the model at ``delta`` assembles every record."""
        return not np.all(self.evaluate(delta)[0] == INFEASIBLE_RESIDUAL)

    def record_residuals(self, focus):
        """(N, 3) unweighted residuals per record, mm (x, y zero for home rows)."""
        out = np.zeros((self.legs.shape[0], 3))
        out[self.pose, :2] = focus[self.pose, :2] - focus[self.home, :2] - self.xy
        out[:, 2] = focus[:, 2] - self.plane
        return out
