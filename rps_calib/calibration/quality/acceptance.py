"""Acceptance test, ISO 9283-style: pose accuracy AP and repeatability RP per test pose.

Test poses per plane: the centre (tilt 0) and four poses at ``fraction`` (80 %) of the
tilt range at the standard azimuths 0, 90, 180, 270 deg. Each pose is attained
``cycles`` times (default 30, quick 5), every axis approaching from the same side
(moving up: a fixed approach direction). The controller commands the model's
s = IK(p̂; z*, k*) / (1 + k̂) and the table offset F̂_xy(s) - F̂_xy(s_home) that puts the
focus on the plane's table origin (the target); the attained focus P_j is the focus in
table coordinates relative to that target (mm), docs/model.md's error vector e with the
actuators' imperfections.

Per pose (ISO 9283, 7.2.1 and 7.2.2): barycentre P̄ = mean P_j; AP = |P̄|;
l_j = |P_j - P̄|; RP = l̄ + 3 S_l (S_l the sample standard deviation of l_j).

*Measured* positions add the measuring chain's errors: the operator's alignment error
on x, y and the probe's trigger scatter on z (the same chain as calibration). With the
qualified noise (σ_c, σ_c, σ_z) the standard uncertainty of AP is
u(AP) = sqrt(Σ_a (P̄_a / AP)² σ_a²) / sqrt(n). The measuring chain alone would show
RP_noise (the expected RP of a noise cloud of n points, Monte Carlo with a fixed seed),
and RP_corrected = sqrt(max(RP² - RP_noise², 0)) estimates the machine's own. Its
interval [low, high] allows for both the scatter of a noise cloud's RP (its 2.5 % and
97.5 % quantiles: with few cycles a noise cloud alone can show a large or a small RP) and
the qualification's confidence interval of σ (RP scales with the noise): low subtracts
the largest noise RP, high the smallest.

Verdict against the requirement (every attained focus within ``limit`` = 0.5 mm, i.e.
AP + RP <= limit): ``pass`` when AP + 2 u(AP) + RP_corrected_high <= limit, ``fail`` when
AP - 2 u(AP) + RP_corrected_low > limit, else ``inconclusive`` (the measuring chain
cannot decide: with a 0.2 mm alignment error RP_noise alone is about 0.6 mm). The raw
measured AP + RP is reported too (the conservative reading). In simulation the true AP
and RP (from the ground truth) stand beside the measured ones.
"""
from dataclasses import dataclass
import math

import numpy as np

from rps_calib.calibration.campaign import procedure
from rps_calib.calibration.campaign.imperfections import ActuatorState, Imperfections
from rps_calib.calibration.campaign.noise import NoiseModel
from rps_calib.calibration.campaign.simulation import touch_off_home
from rps_calib.model.geometry import Geometry
from rps_calib.model.kinematics import axis_from_tilt_azimuth, forward, inverse
from rps_calib.model.table import model_table

#: Requirement: every attained focus within this distance of the target, mm.
DEFAULT_LIMIT = 0.5
#: Cycles per pose (ISO 9283 uses 30) and in quick mode.
DEFAULT_CYCLES = 30
QUICK_CYCLES = 5
#: Azimuths of the four tilted poses, deg.
AZIMUTHS_DEG = (0.0, 90.0, 180.0, 270.0)
#: Monte Carlo draws of the noise-only RP.
_NOISE_DRAWS = 400


def acceptance_poses(planes, tilt_max_deg=20.0, fraction=0.8):
    """Test poses: ``[(plane mm, tilt deg, azimuth deg), ...]``, five per plane."""
    tilt = fraction * tilt_max_deg
    return [pose for z in planes
            for pose in [(float(z), 0.0, 0.0)] + [(float(z), tilt, a) for a in AZIMUTHS_DEG]]


def pose_statistics(points):
    """ISO 9283 AP and RP of attained positions ``points`` (n, 3) about the target 0, mm.

    Returns
    -------
    dict
        ``barycentre`` (3), ``ap``, ``rp``, ``l_mean``, ``l_std``.
    """
    points = np.asarray(points, dtype=float)
    centre = points.mean(axis=0)
    distance = np.linalg.norm(points - centre, axis=1)
    spread = float(distance.std(ddof=1)) if len(points) > 1 else 0.0
    return {'barycentre': centre.tolist(), 'ap': float(np.linalg.norm(centre)),
            'rp': float(distance.mean() + 3.0 * spread), 'l_mean': float(distance.mean()),
            'l_std': spread}


def noise_rp(sigmas, cycles, rng=None, quantiles=None):
    """Expected RP (mm) of ``cycles`` points of pure measurement noise (σ per axis, mm);
    with ``quantiles`` (sequence in [0, 1]) also those quantiles of it:
    ``(mean, [q, ...])``."""
    rng = np.random.default_rng(0) if rng is None else rng
    draws = rng.normal(0.0, 1.0, (_NOISE_DRAWS, cycles, 3)) * np.asarray(sigmas, float)
    rp = np.array([pose_statistics(d)['rp'] for d in draws])
    if quantiles is None:
        return float(rp.mean())
    return float(rp.mean()), [float(q) for q in np.quantile(rp, quantiles)]


@dataclass(frozen=True)
class AcceptanceResult:
    """Outcome of :func:`simulate_acceptance` (mm); :meth:`to_dict` is JSON-able.

    Attributes
    ----------
    poses : list of dict
        Per pose: ``plane_z``, ``tilt_deg``, ``azimuth_deg``, ``measured`` and ``true``
        (:func:`pose_statistics`), ``u_ap``, ``rp_noise``, ``rp_corrected``,
        ``verdict`` (measured) and ``true_verdict``.
    planes : dict
        Per plane: worst measured and true AP, RP and AP + RP, and the plane's verdict
        (``fail`` if any pose fails, else ``inconclusive`` if any is, else ``pass``).
    verdict : str
        Over all planes.
    cycles : int
    limit : float
    noise : (float, float, float)
        Measurement σ per axis used for the uncertainties, mm.
    qualification_id : str
    """

    poses: list
    planes: dict
    verdict: str
    cycles: int
    limit: float
    noise: tuple
    qualification_id: str = ''
    findings: dict = None

    def to_dict(self):
        """JSON-able dict (mm, deg)."""
        return {'verdict': self.verdict, 'findings': self.findings,
                'cycles': self.cycles, 'limit_mm': self.limit,
                'measurement_noise_mm': list(self.noise),
                'qualification_id': self.qualification_id,
                'planes': {f'{k:g}': v for k, v in self.planes.items()},
                'poses': self.poses}


def _combine(verdicts):
    for word in ('fail', 'inconclusive'):
        if word in verdicts:
            return word
    return 'pass'


def simulate_acceptance(truth, model, qualification, noise=NoiseModel(),
                        imperfections=Imperfections(), model_leg_scale=(0.0, 0.0, 0.0),
                        cycles=DEFAULT_CYCLES, planes=None, limit=DEFAULT_LIMIT, rng=None,
                        geometry=Geometry(), tilt_max_deg=20.0):
    """Run the acceptance test on a simulated machine (module docstring).

    Parameters
    ----------
    truth : ParameterSet
        True parameters.
    model : ParameterSet
        The controller's model p̂ (and its leg scales ``model_leg_scale``, fractions).
    qualification : Qualification
        Measurement noise for the uncertainties.
    noise : NoiseModel
        The operator's actual alignment error (simulation).
    imperfections : Imperfections
        The machine's actual imperfections (simulation).
    cycles : int
        Attainments per pose (>= 2).
    planes : sequence of float, optional
        Default: the measuring and the highest plane of ``geometry``.
    limit : float
        Requirement, mm.
    rng : numpy.random.Generator, optional

    Returns
    -------
    AcceptanceResult
    """
    if int(cycles) < 2:
        raise ValueError(f'cycles: {cycles}, at least 2 are needed')
    if not (math.isfinite(limit) and limit > 0):
        raise ValueError(f'limit: {limit} mm, must be > 0')
    rng = np.random.default_rng() if rng is None else rng
    planes = ((geometry.measuring_plane, geometry.highest_plane) if planes is None
              else tuple(float(z) for z in planes))
    model_scale = 1.0 + np.asarray(model_leg_scale, dtype=float)
    state = ActuatorState(imperfections, rng, np.zeros(3), np.zeros(2))
    state.set_directions(np.ones(5))
    s_home = touch_off_home(truth, geometry.measuring_plane + state.trigger, state,
                            geometry)[0]
    home_true = np.asarray(forward(truth, state.actual(s_home, np.zeros(2))[0],
                                   geometry=geometry).focus).reshape(3)
    origin = home_true[:2] - state.actual(s_home, np.zeros(2))[1]
    home_model = np.asarray(forward(model, s_home * model_scale,
                                    geometry=geometry).focus).reshape(3)
    attained = []
    for plane, tilt, azimuth in acceptance_poses(planes, tilt_max_deg):
        axis = axis_from_tilt_azimuth(math.radians(tilt), math.radians(azimuth))
        ik = inverse(model, plane, axis, geometry=geometry, limits=None)
        if not ik.ok[0]:
            raise ValueError(f'acceptance pose {plane:g} mm, tilt {tilt:g}, azimuth '
                             f'{azimuth:g} deg: the model cannot reach it ({ik.messages[0]})')
        legs = ik.legs[0] / model_scale
        table = ik.focus[0, :2] - home_model[:2]
        true_points = []
        for _ in range(int(cycles)):
            state.set_directions(np.ones(5))
            actual_legs, actual_table = state.actual(legs, table)
            focus = np.asarray(forward(truth, actual_legs, geometry=geometry).focus)
            focus = focus.reshape(3)
            true_points.append(np.r_[focus[:2] - actual_table - origin, focus[2] - plane])
        true_points = np.array(true_points)
        measured_points = true_points.copy()
        measured_points[:, :2] += noise.sample(rng, (int(cycles), 2))
        if imperfections.probe_repeatability > 0:
            measured_points[:, 2] += rng.normal(0.0, imperfections.probe_repeatability,
                                                int(cycles))
        attained.append(((plane, tilt, azimuth), measured_points, true_points))
    return evaluate_acceptance(attained, qualification, limit)


def evaluate_acceptance(attained, qualification, limit=DEFAULT_LIMIT):
    """AP, RP, uncertainties and verdicts of attained positions (module docstring).

    Parameters
    ----------
    attained : list of ((float, float, float), ndarray (n, 3), ndarray (n, 3) or None)
        Per test pose: (plane mm, tilt deg, azimuth deg), the measured attained positions
        relative to the target (table coordinates, mm) and the true ones (None when there
        is no ground truth, i.e. on a real machine). Every pose has the same n >= 2.
    qualification : Qualification
        Measurement noise for the uncertainties.
    limit : float
        Requirement, mm.

    Returns
    -------
    AcceptanceResult
    """
    if not attained:
        raise ValueError('acceptance: no test pose was measured')
    cycles = len(attained[0][1])
    if cycles < 2 or any(len(m) != cycles for _, m, _ in attained):
        raise ValueError('acceptance: every pose needs the same number (>= 2) of cycles')
    if not (math.isfinite(limit) and limit > 0):
        raise ValueError(f'limit: {limit} mm, must be > 0')
    sigmas = (qualification.campaign_noise, qualification.campaign_noise,
              qualification.z_noise)
    rp_floor, (rp_noise_low, rp_noise_high) = noise_rp(
        sigmas, int(cycles), quantiles=(0.025, 0.975))
    ci_low, ci_high = (v / qualification.alignment_noise if qualification.alignment_noise > 0
                       else 1.0 for v in qualification.alignment_ci)
    poses = []
    for (plane, tilt, azimuth), measured_points, true_points in attained:
        measured = pose_statistics(measured_points)
        true = None if true_points is None else pose_statistics(true_points)
        centre = np.asarray(measured['barycentre'])
        weights = centre / measured['ap'] if measured['ap'] > 0 else np.ones(3) / math.sqrt(3)
        u_ap = float(math.sqrt(np.sum((weights * sigmas) ** 2) / cycles))
        corrected = [math.sqrt(max(measured['rp'] ** 2 - noise ** 2, 0.0))
                     for noise in (rp_floor, rp_noise_high * ci_high, rp_noise_low * ci_low)]
        verdict = ('pass' if measured['ap'] + 2 * u_ap + corrected[2] <= limit
                   else 'fail' if measured['ap'] - 2 * u_ap + corrected[1] > limit
                   else 'inconclusive')
        poses.append({'plane_z': float(plane), 'tilt_deg': float(tilt),
                      'azimuth_deg': float(azimuth),
                      'measured': measured, 'true': true, 'u_ap': u_ap,
                      'ap_proven_max': measured['ap'] + 2 * u_ap,
                      'rp_noise': rp_floor, 'rp_corrected': corrected[0],
                      'rp_corrected_interval': [corrected[1], corrected[2]],
                      'measured_worst': measured['ap'] + measured['rp'],
                      'verdict': verdict,
                      'true_verdict': None if true is None
                      else 'pass' if true['ap'] + true['rp'] <= limit else 'fail'})
    planes = list(dict.fromkeys(p['plane_z'] for p in poses))
    summary = {}
    for plane in planes:
        rows = [p for p in poses if p['plane_z'] == plane]
        summary[plane] = {
            'ap_max': max(p['measured']['ap'] for p in rows),
            'ap_proven_max': max(p['ap_proven_max'] for p in rows),
            'rp_max': max(p['measured']['rp'] for p in rows),
            'rp_corrected_max': max(p['rp_corrected'] for p in rows),
            'measured_worst': max(p['measured_worst'] for p in rows),
            'verdict': _combine([p['verdict'] for p in rows])}
        if rows[0]['true'] is not None:
            summary[plane].update({
                'true_ap_max': max(p['true']['ap'] for p in rows),
                'true_rp_max': max(p['true']['rp'] for p in rows),
                'true_worst': max(p['true']['ap'] + p['true']['rp'] for p in rows),
                'true_verdict': _combine([p['true_verdict'] for p in rows])})
    verdict = _combine([s['verdict'] for s in summary.values()])
    return AcceptanceResult(poses=poses, planes=summary, verdict=verdict,
                            cycles=int(cycles), limit=float(limit), noise=sigmas,
                            qualification_id=qualification.id,
                            findings=findings(poses, verdict, limit))


def findings(poses, verdict, limit):
    """What the test showed, what it did not and what would decide it, in words (mm).

    Returns
    -------
    dict
        ``proven`` (the AP bound at 2 u and how it stands to the limit), ``unresolved``
        (empty, or why AP + RP is not decided: the chain's own RP against the room the
        limit leaves), ``true`` (the simulation's ground truth, empty without one) and
        ``summary``: one line, ``VERDICT: shown: ...; not shown: ...; would decide it:
        ...`` (a decided verdict leaves nothing open). "Proven" is never said of a bound
        over the limit.
    """
    ap = max(p['ap_proven_max'] for p in poses)
    within = ap <= limit
    proven = (f'accuracy: the AP of every pose is at most {ap:.3f} mm (measured AP + '
              f'2 u(AP)), ' + (f'within the {limit:g} mm limit' if within else
                               f'which does not show it within the {limit:g} mm limit'))
    if verdict == 'pass':
        worst = max(p['ap_proven_max'] + p['rp_corrected_interval'][1] for p in poses)
        shown = (f'every attained focus is within the {limit:g} mm limit (AP + RP at most '
                 f'{worst:.3f} mm at 2 u(AP), the measuring chain\'s own RP allowed for)')
    elif verdict == 'fail':
        missed = [p for p in poses if p['verdict'] == 'fail']
        least = min(p['measured']['ap'] - 2 * p['u_ap'] + p['rp_corrected_interval'][0]
                    for p in missed)
        shown = (f'the attained focus misses the {limit:g} mm limit at {len(missed)} of '
                 f'{len(poses)} poses (AP + RP at least {least:.3f} mm at 2 u(AP))')
        proven += '; the attained focus misses the limit (AP + RP beyond it at 2 u)'
    else:
        shown = (f'AP at most {ap:.3f} mm at 2 u(AP), ' + (
            f'within the {limit:g} mm limit' if within else
            f'over the {limit:g} mm limit, so not shown within it'))
    unresolved = ''
    if verdict == 'inconclusive':
        open_poses = [p for p in poses if p['verdict'] == 'inconclusive']
        worst = max(open_poses, key=lambda p: p['ap_proven_max']
                    + p['rp_corrected_interval'][1])
        low, high = worst['rp_corrected_interval']
        unresolved = (
            f'repeatability not resolved ({len(open_poses)} of {len(poses)} poses): at '
            f'{worst["plane_z"]:g} mm, tilt {worst["tilt_deg"]:g} deg, azimuth '
            f'{worst["azimuth_deg"]:g} deg the measured RP is {worst["measured"]["rp"]:.3f} '
            f'mm, of which the measuring chain alone accounts for about '
            f'{worst["rp_noise"]:.3f} mm; the machine\'s own RP lies between {low:.3f} and '
            f'{high:.3f} mm, and AP + RP can be shown neither within nor beyond the limit '
            f'(up to {worst["ap_proven_max"] + high:.3f} mm); more cycles or a finer '
            f'measurement than the operator\'s alignment would decide it')
        high = max(p['rp_corrected_interval'][1] for p in open_poses)
        shown += (f'; not shown: AP + RP within or beyond the limit at {len(open_poses)} of '
                  f'{len(poses)} poses (the machine\'s own RP up to {high:.3f} mm; the '
                  f'measuring chain alone shows about '
                  f'{max(p["rp_noise"] for p in poses):.3f} mm); would decide it: more '
                  'cycles or a finer measurement than the operator\'s alignment')
    else:
        shown += '; nothing left open'
    true = ''
    summary = f'{verdict.upper()}: shown: {shown}'
    if poses[0]['true'] is not None:
        worst = max(p['true']['ap'] + p['true']['rp'] for p in poses)
        true = (f'simulation ground truth: AP up to {max(p["true"]["ap"] for p in poses):.3f}'
                f' mm, RP up to {max(p["true"]["rp"] for p in poses):.3f} mm, AP + RP up to '
                f'{worst:.3f} mm: {"pass" if worst <= limit else "fail"}')
        summary += (f' | simulation truth (not measurable on a real machine): AP + RP up to '
                    f'{worst:.3f} mm, {"within" if worst <= limit else "over"} the limit')
    return {'proven': proven, 'unresolved': unresolved, 'true': true, 'summary': summary}


def run_acceptance(machine, params, qualification, planes, cycles, geometry, limits,
                   settings, limit=DEFAULT_LIMIT, truth=None, check_cancel=lambda: None,
                   progress=None, tilt_max_deg=None):
    """Run the acceptance test on a machine (:class:`procedure.MachineInterface`).

    Per plane a home (touch-off, the operator marks the origin); per test pose
    (:func:`acceptance_poses`) and cycle: pre-position ``approach`` below the pose on the
    pose's IK path (active model ``params``) with the table
    :data:`procedure.PRE_POSITION` below its target on both axes, then move to the pose
    (every axis approaching from below: the fixed approach direction), read the ground
    truth there (``truth``, simulation), touch off along the path from below and let the
    operator align the table. The measured
    position relative to the target (table coordinates, mm) is ``(T_a - T̂(s_t), -d_t)``:
    the aligned table minus where the model puts the mark under the ball at the touched
    legs s_t, and minus the touch height d_t above the commanded pose along the path (the
    error at the touch stands for the error at the pose; they differ by second-order
    terms over d_t).

    Parameters
    ----------
    params : ParameterSet
        The controller's active model.
    qualification : Qualification
    planes : sequence of float
        Plane heights, mm.
    cycles : int
        Cycles per pose (>= 2).
    settings : procedure.ProbeSettings
    truth : callable(move_result) -> ndarray (3,) or None, optional
        Ground truth after a move (``machine.move``'s return value): the table point
        under the true focus (x, y, table coordinates) and the focus height, mm; read
        after each move to a pose and, for the mark, after an empty move at each home.
        None (or returning None): no true figures.
    check_cancel : callable
        Raises :class:`procedure.Canceled` to stop.
    progress : callable(cycle_index, cycle_count, text), optional

    Returns
    -------
    AcceptanceResult
        Raises :class:`procedure.StepFailed` (a step failed: the test is void),
        :class:`procedure.Canceled` or :class:`procedure.MachineGone`.
    """
    if int(cycles) < 2:
        raise ValueError(f'cycles: {cycles}, at least 2 are needed')
    progress = progress or (lambda i, n, text: None)
    tilt_max = math.degrees(limits.tilt_max) if tilt_max_deg is None else tilt_max_deg
    poses = acceptance_poses(planes, tilt_max)
    total = len(poses) * int(cycles)
    done = 0
    attained = []
    for plane in dict.fromkeys(float(z) for z in planes):
        progress(done, total, f'homing on plane {plane:g} mm')
        h = procedure.home(machine, params, plane, geometry, limits, settings, check_cancel)
        mark = None if truth is None else truth(machine.move())
        start = h.offset
        for pose in (p for p in poses if p[0] == plane):
            _, tilt, azimuth = pose
            path = procedure.pose_path(params, plane,
                                       axis_from_tilt_azimuth(math.radians(tilt),
                                                              math.radians(azimuth)),
                                       geometry, limits, settings.waypoint_step)
            legs = path.legs_at(0.0)
            below = path.legs_at(-settings.approach)
            table = model_table(params, h.legs, h.table, legs, geometry)
            if (np.abs(table) > limits.table_travel - procedure.PRE_POSITION).any():
                raise procedure.StepFailed(
                    f'acceptance pose {plane:g} mm, tilt {tilt:g} deg, azimuth {azimuth:g}'
                    f' deg: the table would need {table.round(3).tolist()} mm, beyond the '
                    f'travel ±{limits.table_travel:g} mm less the pre-position')
            measured, true = [], []
            for cycle in range(int(cycles)):
                check_cancel()
                progress(done, total, f'plane {plane:g} mm, tilt {tilt:g} deg, azimuth '
                                      f'{azimuth:g} deg: cycle {cycle + 1}/{cycles}')
                machine.move(below, table - procedure.PRE_POSITION)
                moved = machine.move(legs, table)
                seen = None if mark is None else truth(moved)
                if seen is not None:
                    true.append(np.r_[seen[:2] - mark[:2], seen[2] - plane])
                touch = procedure.touch_off(machine, path, start, settings, check_cancel)
                aligned = np.asarray(machine.align(plane, done, total, False), float)
                start = touch.d
                expected = model_table(params, h.legs, h.table, touch.legs, geometry)
                measured.append(np.r_[aligned - expected, -touch.d])
                done += 1
            attained.append((pose, np.array(measured),
                             np.array(true) if len(true) == len(measured) else None))
    if any(t is None for _, _, t in attained):
        attained = [(pose, m, None) for pose, m, _ in attained]
    return evaluate_acceptance(attained, qualification, limit)
