"""Robust rejection of gross errors in the pose records (the ``robust`` option).

A record is rejected when its studentized x/y residual is beyond
sqrt(2 ln(P / p)) noise units (P pose records, p the family-wise chance that
clean Gaussian data lose a record), at most ``max_rejected_fraction`` of the
poses. Residuals in mm; records as in ``docs/model.md``.
"""
import math

import numpy as np

from rps_calib.calibration.identification.residual_problem import ResidualProblem
from rps_calib.model.kinematics import forward


def robust_sigma(residuals):
    """Normal-consistent robust standard deviation (1.4826 * MAD), mm."""
    if residuals.size == 0:
        return 0.0
    return float(1.4826 * np.median(np.abs(residuals - np.median(residuals))))


def outliers(records, kept, problem, delta, lin, options, sigma=None):
    """Pose records whose studentized x/y residual is beyond the robust threshold.

    Residuals of the used records (``kept``, the rows of ``records`` that
    ``problem`` holds) are divided by sqrt(1 - h), h the leverage of the row in
    the fit linearised at ``delta`` (``lin``, see
    :func:`~rps_calib.calibration.identification.identifiability.linearise`), so that
    well-fitted high-leverage records do not hide; the noise is ``sigma`` or,
    if None, 1.4826 * MAD of those (robust, for the first screening). Returns
    ``{index: (score, residual (3,) mm)}``, worst first, at most
    ``max_rejected_fraction`` of the poses.
    """
    full = ResidualProblem(records, problem.base, problem.free, problem.z_weight,
                           problem.geometry)
    fk = forward(full.vector(delta), records.legs, geometry=problem.geometry)
    res = full.record_residuals(np.asarray(fk.focus))
    leverage = lin.leverage
    n = problem.pose.size
    used = kept[problem.pose]
    student = res[:, :2].copy()
    for axis in range(2):
        room = np.clip(1.0 - leverage[axis * n:(axis + 1) * n], 1e-6, None)
        student[used, axis] /= np.sqrt(room)
    if sigma is None:
        sigma = robust_sigma(student[used].ravel())
    if not sigma > 0:
        return {}
    score = np.linalg.norm(student, axis=1) / sigma
    threshold = math.sqrt(2.0 * math.log(records.n_poses / options.outlier_probability))
    candidates = np.flatnonzero(records.is_pose & (score > threshold))
    limit = int(options.max_rejected_fraction * records.n_poses)
    worst = candidates[np.argsort(-score[candidates])][:limit]
    return {int(i): (float(score[i]), res[i]) for i in worst}
