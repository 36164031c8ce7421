"""Model adequacy: are the residuals of a fit the qualified noise, or an unmodelled error?

After a fit, every residual is normalised by the qualified noise
(:mod:`rps_calib.calibration.quality.qualification`): x, y of the pose records by the campaign
noise σ_c, z of every record by σ_z. Two tests, each at level ``alpha``:

1. *Global*: the weighted residual sum S = Σ r² against its degrees of freedom
   ν = residuals - identified directions. With exactly known noise S ~ χ²(ν); the noise
   is itself estimated by the qualification with ν_q degrees of freedom, so
   (S / ν) ~ F(ν, ν_q) (the chi-square test with the qualification's own uncertainty;
   with ν_q = 16 from 10 repeats a clean fit must exceed about 1.6x to be flagged).
   ``ratio`` = sqrt(S / ν) is "the residuals are ratio x the qualified noise".
2. *Structure*: each candidate unmodelled error has a signature, the change of the
   normalised residuals per unit of it; projected orthogonally to the model's Jacobian
   (what the parameters cannot absorb) and regressed on the residuals, it explains
   ΔS; F = ΔS / ((S - ΔS) / (ν - 1)) ~ F(1, ν - 1) needs no noise level, so it is
   sensitive where the global test is not. Candidates: a scale error of each leg (ppm),
   a reversal error of each table axis (its direction per record from the order of the
   records) and a height error of each measuring plane but the first. The p-values are
   Bonferroni-corrected over the candidates.

The fit is *flagged* when either test rejects. The result also gives the normalised RMS
per plane and per leg direction (x, y residuals projected on the horizontal direction
u_i of leg i), for the report.
"""
from dataclasses import dataclass
import math

import numpy as np
from scipy import stats

from rps_calib.calibration.identification.leg_scale import identify_leg_scale, record_model, stack
from rps_calib.model.geometry import BASE_ANGLES, Geometry

#: Default level of both tests.
DEFAULT_ALPHA = 0.01


@dataclass(frozen=True)
class FitNoise:
    """Noise levels estimated by a fit itself, in place of a :class:`Qualification` when
    none is known (``dof_xy`` 0: :func:`check_adequacy` then runs the structure test only,
    since residuals cannot be tested against a noise estimated from them).

    Attributes
    ----------
    campaign_noise, z_noise : float
        x, y and z noise of a record, mm.
    """

    campaign_noise: float
    z_noise: float
    dof_xy: int = 0
    id: str = ''

    @classmethod
    def of_fit(cls, sigma, z_weight):
        """From a fit's x, y noise estimate ``sigma`` (mm) and its z weight."""
        return cls(float(sigma), float(sigma) / float(z_weight))


@dataclass(frozen=True)
class Adequacy:
    """Outcome of :func:`check_adequacy` (JSON-able via :meth:`to_dict`).

    Attributes
    ----------
    flagged : bool
        True when the residuals are not the qualified noise.
    ratio : float
        sqrt(S / ν): RMS normalised residual.
    statistic, dof, qualification_dof : float, int, int
        S, ν and ν_q.
    p_value : float
        Of the global test.
    candidates : tuple of dict
        Per candidate signature: ``name``, ``estimate`` and ``unit``, ``explained``
        (fraction of S), ``p_value`` (Bonferroni-corrected), sorted most significant first.
    per_plane : dict
        ``{plane: {'rms_xy': .., 'rms_z': ..}}`` normalised RMS.
    per_leg_direction : list of float
        Normalised RMS of the x, y residuals along u_1, u_2, u_3.
    message : str
    qualification_id : str
    """

    flagged: bool
    ratio: float
    statistic: float
    dof: int
    qualification_dof: int
    p_value: float
    candidates: tuple
    per_plane: dict
    per_leg_direction: list
    message: str
    qualification_id: str = ''

    def to_dict(self):
        """JSON-able dict."""
        return {'flagged': self.flagged, 'ratio': self.ratio, 'statistic': self.statistic,
                'dof': self.dof, 'qualification_dof': self.qualification_dof,
                'p_value': self.p_value, 'candidates': list(self.candidates),
                'per_plane': {f'{k:g}': v for k, v in self.per_plane.items()},
                'per_leg_direction': self.per_leg_direction, 'message': self.message,
                'qualification_id': self.qualification_id}


def table_directions(records):
    """Approach direction (+1 / -1) of each table axis per record, (N, 2).

    From the order of the records: the sign of the change of the table reading from the
    previous record (home rows read 0); an axis that does not move keeps its direction;
    +1 before the first motion.
    """
    out = np.ones((len(records), 2))
    previous, direction = np.zeros(2), np.ones(2)
    for i, reading in enumerate(records.table_xy):
        step = np.sign(reading - previous)
        direction = np.where(step != 0, step, direction)
        out[i] = direction
        previous = reading
    return out


def _signatures(records, d_scale, xy_noise, z_noise):
    """Candidate signatures as normalised residual columns: list of (name, unit, column)."""
    pose = records.is_pose
    out = []
    for i in range(3):
        _, column = stack(records, np.zeros((len(records), 3)), [d_scale[:, :, i:i + 1] * 1e-6],
                          xy_noise, z_noise)
        out.append((f'leg scale error on leg {i + 1}', 'ppm', -column[:, 0]))
    directions = table_directions(records)
    home = records.home_index[pose]
    zeros_z = np.zeros(len(records))
    for axis, name in enumerate('xy'):
        lag = -(directions[pose, axis] - directions[home, axis]) / 2.0
        parts = [np.zeros(pose.sum()), np.zeros(pose.sum())]
        parts[axis] = lag / xy_noise
        out.append((f'reversal error of table axis {name}', 'mm',
                    np.concatenate(parts + [zeros_z])))
    for plane in records.planes[1:]:
        column = np.concatenate([np.zeros(2 * pose.sum()),
                                 (records.plane_z == plane) / z_noise])
        out.append((f'height error of plane {plane:g} mm', 'mm', column))
    return out


def check_adequacy(records, parameters, rank, qualification, used=None, leg_scale=None,
                   alpha=DEFAULT_ALPHA, geometry=Geometry()):
    """Test the residuals of a fit against the qualified noise (module docstring).

    Parameters
    ----------
    records : MeasurementSet
    parameters : ParameterSet
        The fitted model.
    rank : int
        Identified directions of the fit (21-parameter: ``result.rank``).
    qualification : Qualification or FitNoise
        The noise levels (a :class:`FitNoise`: structure test only).
    used : array of int, optional
        Indices of the records the fit used (default all; a robust fit's rejected
        records are left out).
    leg_scale : array (3,), optional
        Leg scale factors of an extended fit (fractions); its Jacobian then includes
        their columns, so a leg scale error is no longer a candidate it misses.
    alpha : float
        Level of each test.

    Returns
    -------
    Adequacy
    """
    if used is not None:
        records = records.select(np.asarray(used))
    extended = leg_scale is not None
    scale = np.zeros(3) if leg_scale is None else np.asarray(leg_scale, dtype=float)
    xy_noise, z_noise = qualification.campaign_noise, qualification.z_noise
    residuals, d_params, d_scale = record_model(parameters, scale, records, geometry)
    model_columns = [d_params, d_scale] if extended else [d_params]
    r, jac = stack(records, residuals, model_columns, xy_noise, z_noise)
    statistic = float(r @ r)
    dof = int(r.size - rank)
    if dof < 2:
        raise ValueError(f'adequacy: {r.size} residuals for {rank} directions leave '
                         f'{dof} degrees of freedom, at least 2 are needed')
    q_dof = int(qualification.dof_xy)
    p_value = float(stats.f.sf(statistic / dof, dof, q_dof)) if q_dof > 0 else 1.0
    u, s, _ = np.linalg.svd(jac, full_matrices=False)
    span = u[:, s > 1e-8 * s[0]]
    signatures = [c for c in _signatures(records, d_scale, xy_noise, z_noise)
                  if not (extended and c[0].startswith('leg scale'))]
    candidates = []
    for name, unit, column in signatures:
        perp = column - span @ (span.T @ column)
        norm2 = float(perp @ perp)
        if norm2 <= 1e-12 * max(float(column @ column), 1e-300):
            continue
        coefficient = float(perp @ r) / norm2
        explained = coefficient ** 2 * norm2
        rest = max(statistic - explained, 1e-300)
        f_value = explained / (rest / (dof - 1))
        p = min(1.0, float(stats.f.sf(f_value, 1, dof - 1)) * len(signatures))
        candidates.append({'name': name, 'estimate': coefficient, 'unit': unit,
                           'explained': explained / statistic if statistic > 0 else 0.0,
                           'p_value': p})
    candidates.sort(key=lambda c: c['p_value'])
    ratio = math.sqrt(statistic / dof)
    structured = [c for c in candidates if c['p_value'] < alpha]
    flagged = p_value < alpha or bool(structured)
    pose = records.is_pose
    n = int(pose.sum())
    per_plane = {}
    for plane in records.planes:
        on = records.plane_z == plane
        xy = np.concatenate([r[:n][on[pose]], r[n:2 * n][on[pose]]])
        per_plane[plane] = {'rms_xy': float(np.sqrt(np.mean(xy ** 2))) if xy.size else 0.0,
                            'rms_z': float(np.sqrt(np.mean(r[2 * n:][on] ** 2)))}
    angles = np.asarray(BASE_ANGLES)
    xy = np.column_stack([r[:n], r[n:2 * n]])
    per_leg = [float(np.sqrt(np.mean((xy @ [math.cos(a), math.sin(a)]) ** 2))) if n else 0.0
               for a in angles]
    message = _message(flagged, ratio, p_value, structured, alpha, q_dof > 0)
    return Adequacy(flagged=flagged, ratio=ratio, statistic=statistic, dof=dof,
                    qualification_dof=q_dof, p_value=p_value, candidates=tuple(candidates),
                    per_plane=per_plane, per_leg_direction=per_leg, message=message,
                    qualification_id=qualification.id)


def _message(flagged, ratio, p_value, structured, alpha, qualified=True):
    head = (f'residuals {ratio:.2g}x the qualified noise (p = {p_value:.2g})' if qualified
            else 'residuals against the fit\'s own noise estimate (no qualification: '
                 'pattern test only)')
    if not flagged:
        return head + (f': consistent with the qualified noise at level {alpha:g}'
                       if qualified else f': no known pattern at level {alpha:g}')
    if not structured:
        return head + ': larger than the qualified noise, no known pattern'
    best = structured[0]
    return (head + f'; pattern consistent with a {best["name"]} '
            f'({best["estimate"]:.3g} {best["unit"]}, explains '
            f'{100 * best["explained"]:.0f} % of the sum, p = {best["p_value"]:.2g})')


def compare_extended(base, extended, alpha=DEFAULT_ALPHA):
    """Does the extended model help? Nested-model F-test of the two fits' sums.

    Parameters
    ----------
    base, extended : Adequacy
        :func:`check_adequacy` of the 21-parameter fit and of the extended fit.

    Returns
    -------
    dict
        ``helps`` (bool: the drop of S is significant at ``alpha``), ``p_value``,
        ``ratio_before``, ``ratio_after``, ``message``.
    """
    extra = max(base.dof - extended.dof, 1)
    drop = max(base.statistic - extended.statistic, 0.0)
    f_value = (drop / extra) / (extended.statistic / extended.dof)
    p = float(stats.f.sf(f_value, extra, extended.dof))
    helps = p < alpha
    verdict = 'helps' if helps else 'does not help'
    return {'helps': helps, 'p_value': p, 'ratio_before': base.ratio,
            'ratio_after': extended.ratio, 'extra_directions': extra,
            'message': f'leg scale factors {verdict}: residuals {base.ratio:.2g}x -> '
                       f'{extended.ratio:.2g}x the qualified noise (p = {p:.2g})'}


def assess_fit(records, result, qualification, alpha=DEFAULT_ALPHA, geometry=Geometry()):
    """Adequacy of a 21-parameter fit and, when flagged, whether leg scale factors help.

    Parameters
    ----------
    records : MeasurementSet
        The records given to the fit.
    result : IdentificationResult
    qualification : Qualification

    Returns
    -------
    dict
        ``adequacy`` (:meth:`Adequacy.to_dict`) and, when the fit is flagged with a leg
        scale pattern, ``leg_scale``: the full extension (3 factors) and the best single
        leg (smallest residual sum), each with its fit (:meth:`ExtendedResult.to_dict`),
        its adequacy message and :func:`compare_extended`'s verdict.
    """
    rejected = {r['index'] for r in result.rejected}
    used = np.array([i for i in range(len(records)) if i not in rejected])
    base = check_adequacy(records, result.parameters, result.rank, qualification, used,
                          alpha=alpha, geometry=geometry)
    out = {'adequacy': base.to_dict()}
    if not any(c['name'].startswith('leg scale') and c['p_value'] < alpha
               for c in base.candidates):
        return out
    subset = records.select(used)
    fits = {'all legs': identify_leg_scale(subset, result.parameters,
                                           qualification.campaign_noise,
                                           qualification.z_noise, geometry=geometry)}
    single = []
    for leg in (1, 2, 3):
        fit = identify_leg_scale(subset, result.parameters, qualification.campaign_noise,
                                 qualification.z_noise, geometry=geometry, legs=(leg,))
        check = check_adequacy(subset, fit.parameters, fit.rank, qualification,
                               leg_scale=fit.leg_scale_ppm * 1e-6, alpha=alpha,
                               geometry=geometry)
        single.append((check.statistic, leg, fit))
    _, leg, fit = min(single, key=lambda item: item[0])
    fits[f'leg {leg}'] = fit
    out['leg_scale'] = {}
    for label, fit in fits.items():
        after = check_adequacy(subset, fit.parameters, fit.rank, qualification,
                               leg_scale=fit.leg_scale_ppm * 1e-6, alpha=alpha,
                               geometry=geometry)
        out['leg_scale'][label] = {'fit': fit.to_dict(), 'adequacy': after.message,
                                   'verdict': compare_extended(base, after, alpha)}
    return out


def select_leg_scale(records, parameters, rank, qualification, alpha=DEFAULT_ALPHA,
                     geometry=Geometry()):
    """The extended model the adequacy check chooses: leg scale factors added one at a time.

    When the 21-parameter fit is flagged, the scale factor of the leg whose addition
    leaves the smallest residual sum is added if the nested F-test
    (:func:`compare_extended`) says it helps at ``alpha``, and so on for the remaining
    legs (forward selection; at most the three factors). A flagged fit with no helpful
    factor, and an adequate fit, keep the 21 parameters: a factor the data do not ask
    for only adds variance (three factors cost about a third in accuracy on a clean
    machine, ``rps-calib study --imperfections``).

    Parameters
    ----------
    records : MeasurementSet
        The records of the fit.
    parameters : ParameterSet
        The 21-parameter solution; ``rank`` its identified directions.
    qualification : Qualification

    Returns
    -------
    (ExtendedResult or None, Adequacy)
        The chosen extension (None: the 21 parameters) and its adequacy.
    """
    current = check_adequacy(records, parameters, rank, qualification, alpha=alpha,
                             geometry=geometry)
    if not current.flagged:
        return None, current
    chosen, fit = [], None
    while len(chosen) < 3:
        trials = []
        for leg in (1, 2, 3):
            if leg in chosen:
                continue
            candidate = identify_leg_scale(records, parameters, qualification.campaign_noise,
                                           qualification.z_noise, geometry=geometry,
                                           legs=chosen + [leg])
            check = check_adequacy(records, candidate.parameters, candidate.rank,
                                   qualification, leg_scale=candidate.leg_scale_ppm * 1e-6,
                                   alpha=alpha, geometry=geometry)
            trials.append((check.statistic, leg, candidate, check))
        _, leg, candidate, check = min(trials, key=lambda item: item[0])
        if not compare_extended(current, check, alpha)['helps']:
            break
        chosen.append(leg)
        fit, current = candidate, check
    return fit, current
