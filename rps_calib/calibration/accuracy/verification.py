"""Held-out verification: how well a model predicts records it was not fitted to.

On a real machine the truth is unknown; what an operator can measure is a
fresh verification campaign (new poses, same procedure) and the residuals of
the active model on it. For each ``pose`` record k with home row h(k) on its
plane (docs/model.md's record model):

    r_xy = [F(p̂; s_k) - F(p̂; s_h(k))]_xy - (x_k, y_k),    r_z = F_z(p̂; s_k) - plane_z,

in mm, base frame. r_xy is the model's error in predicting where the table
must go; it contains the operator's alignment noise (about √2·σ per record
for independent per-axis noise σ on the record, none on home), so a perfect
model shows the noise floor, a poor one millimetres.

Examples
--------
>>> from rps_calib.model.parameters import ParameterSet
>>> res = holdout_residuals(ParameterSet.nominal(), records)   # doctest: +SKIP
>>> res.stats()['xy_rms']                                        # doctest: +SKIP
"""
from dataclasses import dataclass

import numpy as np

from rps_calib.model.geometry import Geometry
from rps_calib.model.kinematics import forward


@dataclass(frozen=True)
class HoldoutResiduals:
    """Residuals of a model on the pose records of a measurement set.

    Attributes
    ----------
    labels : tuple of str
        Label of each pose record (from the measurement set).
    xy : ndarray, shape (P, 2)
        Predicted minus measured table offset, mm.
    z : ndarray, shape (P,)
        Predicted focus height minus the plane height, mm.
    failed : ndarray of bool, shape (P,)
        Records the model's FK could not assemble (their residuals are NaN).
    """

    labels: tuple
    xy: np.ndarray
    z: np.ndarray
    failed: np.ndarray

    @property
    def xy_norm(self):
        """|r_xy| per record, mm, shape (P,)."""
        return np.linalg.norm(self.xy, axis=1)

    def stats(self):
        """Summary in mm: ``count``, ``failed``, ``xy_rms``, ``xy_max``, ``z_rms``, ``z_max``.

        ``xy_rms`` is the RMS of |r_xy| over the records; the maxima are of
        absolute values. Failed records are counted, not averaged.
        """
        ok = ~self.failed
        norm = self.xy_norm[ok]
        z = np.abs(self.z[ok])
        empty = norm.size == 0
        return {'count': int(self.failed.size), 'failed': int(self.failed.sum()),
                'xy_rms': float('nan') if empty else float(np.sqrt(np.mean(norm ** 2))),
                'xy_max': float('nan') if empty else float(norm.max()),
                'z_rms': float('nan') if empty else float(np.sqrt(np.mean(z ** 2))),
                'z_max': float('nan') if empty else float(z.max())}


def holdout_residuals(model, records, geometry=Geometry()):
    """Residuals of ``model`` on every pose record of ``records``.

    Parameters
    ----------
    model : ParameterSet or array_like (21,)
        The model p̂ (vector units: mm, rad).
    records : MeasurementSet
        Verification records (home + pose rows), mm.
    geometry : Geometry
        Nominal geometry.

    Returns
    -------
    HoldoutResiduals

    Raises
    ------
    ValueError
        If ``records`` holds no pose record.
    """
    pose = np.flatnonzero(records.is_pose)
    if pose.size == 0:
        raise ValueError('records: no pose record to verify against (home rows only)')
    fk = forward(model, records.legs, geometry=geometry)
    focus = np.asarray(fk.focus, dtype=float)
    home = records.home_index[pose]
    xy = (focus[pose, :2] - focus[home, :2]) - records.table_xy[pose]
    z = focus[pose, 2] - records.plane_z[pose]
    failed = ~(np.asarray(fk.ok)[pose] & np.asarray(fk.ok)[home])
    xy[failed] = np.nan
    z[failed] = np.nan
    return HoldoutResiduals(tuple(records.labels[i] for i in pose), xy, z, failed)
