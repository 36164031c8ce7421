"""The ROS-free measurement procedure against machines without time or DDS.

A simulated machine (:class:`~rps_calib.calibration.campaign.machine_sim.SimulatedMachine`, the
driver's physics, moving instantly) and fakes built on it: contact found and the record
on the true plane; the probe touch agrees with the old bisection over move + contact to
within its 0.002 mm; no contact within the search; already touching at the start; lost
contact on the slow probe; cancel; a failed pose skipped and reported; a machine that
stops answering; a resumed (partial) campaign; goals per pose.
"""
import math

import numpy as np
import pytest

from rps_calib.calibration.campaign import procedure as P
from rps_calib.calibration.identification.estimate import identify, IdentificationOptions
from rps_calib.calibration.planning.design import make_design, random_design
from rps_calib.calibration.accuracy.evaluation import score_model
from rps_calib.calibration.campaign.machine_sim import plan_probe, sample_path, SimulatedMachine
from rps_calib.calibration.campaign.measurements import MeasurementSet
from rps_calib.io.machine_file import random_machine
from rps_calib.model import axis_from_tilt_azimuth, forward

MACHINE = random_machine(29)
SETTINGS = P.ProbeSettings()
PLANES = (1015.0, 1215.0)


def _sim(machine=MACHINE, **kw):
    m = machine
    return SimulatedMachine(m.parameters, m.geometry, m.limits, m.planes, m.contact_tolerance,
                            m.probe_travel, m.operator_noise, np.random.default_rng(3), **kw)


def _poses(n=8, planes=PLANES, design='random'):
    d = (make_design(n, 'doptimal', planes) if design == 'doptimal'
         else random_design(n, planes, np.random.default_rng(n)))
    return [P.PoseSpec(float(z), float(t), float(a))
            for z, t, a in zip(d.plane_z, d.tilt, d.azimuth)]


def _run(machine, poses, **kw):
    records = []
    out = P.run_campaign(machine, MACHINE.parameters.nominal(), poses, MACHINE.geometry,
                         MACHINE.limits, SETTINGS, lambda *r: records.append(r), **kw)
    return out, records


def _measurement_set(records):
    return MeasurementSet.from_arrays(
        [r[2] for r in records], ['home' if r[0] == P.HOME_KIND else 'pose' for r in records],
        [r[3] for r in records], [r[4] for r in records])


def test_a_plane_is_measured_in_azimuth_order():
    out, _ = _run(_Counting(), _poses(6, (1015.0,)))
    azimuths = [_poses(6, (1015.0,))[i].azimuth % (2 * math.pi) for i in out.measured]
    assert azimuths == sorted(azimuths) and len(out.measured) == 6


def test_planes_are_visited_nearest_first_from_where_the_legs_are():
    nominal = MACHINE.parameters.nominal()
    high = P.home_legs(nominal, 1215.0, MACHINE.geometry)
    assert P.plane_order(nominal, [1015.0, 1215.0, 1015.0], MACHINE.geometry) == [1015.0, 1215.0]
    assert P.plane_order(nominal, [1015.0, 1215.0], MACHINE.geometry, high) == [1215.0, 1015.0]
    # Three planes from the highest: its neighbour next, not the first one listed.
    assert (P.plane_order(nominal, [1015.0, 1115.0, 1215.0], MACHINE.geometry, high + 1.0)
            == [1215.0, 1115.0, 1015.0])
    # The campaign homes on the nearest plane first.
    out, records = _run(_sim(legs=high), _poses(6), legs=high)
    assert [h.plane for h in out.homes] == [1215.0, 1015.0]
    assert records[0][0] == P.HOME_KIND and records[0][2] == 1215.0


def test_sample_path_runs_the_leading_leg_at_the_feed():
    wps = np.array([[800.0, 800.0, 800.0], [801.0, 800.5, 800.0], [802.0, 801.0, 800.0]])
    s = sample_path(wps, 2.0, 1e-3)          # 2 um per sample on the leading leg
    step = np.abs(np.diff(s, axis=0)).max(axis=1)
    np.testing.assert_allclose(step[:-1], 0.002, rtol=1e-9)
    assert len(s) == 1001 and (s[0] == wps[0]).all() and (s[-1] == wps[-1]).all()


def test_campaign_records_touch_the_true_planes_and_calibrate():
    sim = _sim()
    out, records = _run(sim, _poses(30, design='doptimal'))
    assert out.status == 'done' and out.failed == [] and len(out.homes) == 2
    assert len(out.measured) == 30
    data = _measurement_set(records)
    focus = forward(MACHINE.parameters, data.legs).focus
    true = np.array([dict(MACHINE.planes)[z] for z in data.plane_z])
    # On the plane to within the contact tolerance and the touch resolution.
    res = SETTINGS.resolution(out.servo_period)
    assert res == pytest.approx(0.0005)
    below = true - focus[:, 2]
    assert below.max() <= MACHINE.contact_tolerance + 1e-6
    assert below.min() >= MACHINE.contact_tolerance - 2 * res - 1e-4
    fit = identify(data, IdentificationOptions())
    assert fit.success
    assert max(s.stats()['max'] for s in score_model(MACHINE.parameters, fit.parameters)) < 0.5


def _bisect(sim, legs_at, lo, hi, resolution=0.002):
    """The old touch-off: move + contact, bisection to ``resolution``; d of the touch."""
    def contact(d):
        sim.move(legs=legs_at(d))
        return sim._contact(sim.legs)
    assert not contact(lo) and contact(hi)
    while hi - lo > resolution:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if contact(mid) else (mid, hi)
    return legs_at(hi)


def test_probe_touch_agrees_with_the_old_bisection_within_its_resolution():
    sim = _sim()
    params = MACHINE.parameters.nominal()
    for pose in _poses(6):
        path = P.pose_path(params, pose.plane, axis_from_tilt_azimuth(pose.tilt, pose.azimuth),
                           MACHINE.geometry, MACHINE.limits, SETTINGS.waypoint_step)
        touch = P.touch_off(sim, path, 0.0, SETTINGS)
        old = _bisect(sim, path.legs_at, touch.d - 2.0, touch.d + 2.0)
        z_new = forward(MACHINE.parameters, touch.legs).focus[0, 2]
        z_old = forward(MACHINE.parameters, old).focus[0, 2]
        assert abs(z_new - z_old) <= 0.002
        assert np.abs(touch.legs - old).max() <= 0.002 * 1.5


class _Counting(SimulatedMachine):
    """Counts the probing goals and lets a test change what the probe answers."""

    def __init__(self, answer=None, **kw):
        m = MACHINE
        super().__init__(m.parameters, m.geometry, m.limits, m.planes, m.contact_tolerance,
                         m.probe_travel, m.operator_noise, np.random.default_rng(1), **kw)
        self.answer = answer
        self.probes = []

    def probe(self, waypoints, feed, edge=P.RISING, table=None):
        self.probes.append((np.asarray(waypoints), feed))
        if self.answer is not None:
            result = self.answer(self, waypoints, feed)
            if result is not None:
                return result
        return super().probe(waypoints, feed, edge, table)


def test_two_probing_goals_per_touch():
    sim = _Counting()
    out, records = _run(sim, _poses(10))
    assert out.status == 'done' and len(out.measured) == 10
    assert sim.goals == 2 * (10 + 2)     # two probes per pose and per home, no plain moves
    fast = [f for _, f in sim.probes[::2]]
    slow = [f for _, f in sim.probes[1::2]]
    assert set(fast) == {SETTINGS.fast_feed} and set(slow) == {SETTINGS.slow_feed}


def test_no_contact_within_the_search_fails_the_pose_with_the_reason():
    # The 1100 mm plane is not mounted: homing there fails, the other plane is measured.
    poses = _poses(4, (1015.0,)) + [P.PoseSpec(1100.0, 0.2, 1.0)]
    out, records = _run(_Counting(), poses)
    assert out.status == 'done' and out.failed == [4]
    assert 'homing on plane 1100 mm failed: no probe contact within 15 mm' in out.reasons[0]
    assert len(records) == 5


def test_already_touching_at_the_start_starts_lower():
    moved = []

    def answer(sim, waypoints, feed):
        if feed == SETTINGS.fast_feed and len(sim.probes) == 3 and not moved:
            moved.append(True)                         # the first pose's first probe
            return P.ProbeResult(P.ALREADY_TRIGGERED, sim.legs, sim.table, 1e-3)
        return None

    sim = _Counting(answer)
    out, _ = _run(sim, _poses(2, (1015.0,)))
    assert out.status == 'done' and len(out.measured) == 2
    first, second = sim.probes[2][0], sim.probes[3][0]
    # The retry starts `approach` further down the path (the legs shorten).
    assert (second[0] < first[0] - 1.0).all()
    assert len(sim.probes) == 2 * 3 + 1


def test_touching_everywhere_fails_with_the_reason():
    sim = _Counting(lambda s, w, f: P.ProbeResult(P.ALREADY_TRIGGERED, s.legs, s.table, 1e-3))
    out, records = _run(sim, _poses(2, (1015.0,)))
    assert sorted(out.failed) == [0, 1] and records == []
    assert 'probe touches at every point down to -15 mm' in out.reasons[0]


def test_lost_contact_on_the_slow_probe_fails_the_pose_and_the_campaign_goes_on():
    calls = []

    def answer(sim, waypoints, feed):
        calls.append(feed)
        if feed == SETTINGS.slow_feed and len(calls) == 4:    # the first pose's slow probe
            return P.ProbeResult(P.NO_CONTACT, sim.legs, sim.table, 1e-3)
        return None

    out, records = _run(_Counting(answer), _poses(3, (1015.0,)))
    assert len(out.failed) == 1 and sorted(out.failed + out.measured) == [0, 1, 2]
    assert 'lost the probe contact' in out.reasons[0]
    assert [r[1] for r in records] == [-1] + out.measured


def test_an_unreachable_pose_is_skipped_and_reported():
    poses = _poses(3, (1015.0,))
    poses.insert(1, P.PoseSpec(1015.0, math.radians(45.0), 0.0))
    out, records = _run(_Counting(), poses)
    assert out.status == 'done' and out.failed == [1] and sorted(out.measured) == [0, 2, 3]
    assert out.reasons[0].startswith('unreachable:')


def test_cancel_keeps_the_records_made():
    sim = _Counting()
    records = []

    def check():
        if len(records) >= 3:
            raise P.Canceled()

    out = P.run_campaign(sim, MACHINE.parameters.nominal(), _poses(6, (1015.0,)),
                         MACHINE.geometry, MACHINE.limits, SETTINGS,
                         lambda *r: records.append(r), check_cancel=check)
    assert out.status == 'canceled' and len(records) == 3 and len(out.measured) == 2


def test_a_machine_that_stops_answering_ends_the_campaign():
    records = []

    def answer(sim, waypoints, feed):
        if len(records) >= 3:             # after the home and two poses
            raise P.MachineGone('no answer within 120 s')
        return None

    out = P.run_campaign(_Counting(answer), MACHINE.parameters.nominal(),
                         _poses(6, (1015.0,)), MACHINE.geometry, MACHINE.limits, SETTINGS,
                         lambda *r: records.append(r))
    assert out.status == 'machine_gone' and 'no answer' in out.message
    assert len(out.measured) == 2 and len(records) == 3 and out.failed == []


def test_a_resumed_campaign_measures_only_the_missing_poses_after_a_new_home():
    poses = _poses(12)
    sim = _Counting()
    out, records = _run(sim, poses, todo=[0, 3, 11])
    assert sorted(out.measured) == [0, 3, 11]
    planes = [poses[i].plane for i in (0, 3, 11)]
    homes = [r[2] for r in records if r[0] == P.HOME_KIND]
    assert homes == list(dict.fromkeys(planes))       # one fresh home per plane, first
    plane_of_record = []                              # each pose after its plane's home
    for r in records:
        if r[0] == P.HOME_KIND:
            plane_of_record.append(r[2])
        else:
            assert poses[r[1]].plane == plane_of_record[-1]


def test_probe_plan_latches_on_the_encoder_grid_and_reports_already_triggered():
    m = MACHINE
    true = [t for _, t in m.planes]
    legs = np.linspace([700.0] * 3, [900.0] * 3, 3)
    plan = plan_probe(m.parameters, m.geometry, true, m.contact_tolerance, m.probe_travel,
                      legs, 5.0, 1e-3, 1e-4)
    assert plan.triggered
    np.testing.assert_allclose(plan.latched, np.round(plan.latched / 1e-4) * 1e-4, atol=1e-9)
    again = plan_probe(m.parameters, m.geometry, true, m.contact_tolerance, m.probe_travel,
                       np.array([plan.samples[-1], plan.samples[-1] + 1.0]), 5.0, 1e-3, 1e-4)
    assert again.already and not again.triggered


def test_an_extended_campaign_keeps_the_homes_it_is_given():
    poses = _poses(12)
    first = list(range(8))
    sim = _sim()                                      # the same machine, still homed
    out, records = _run(sim, poses, todo=first)
    held = {h.plane: h for h in out.homes}
    again, more = _run(sim, poses, todo=[8, 9, 10, 11], homes=held)
    assert again.failed == [], again.reasons
    assert sorted(again.measured) == [8, 9, 10, 11]
    assert [r for r in more if r[0] == P.HOME_KIND] == []     # no new home, no home record
    assert {h.plane for h in again.homes} <= set(held)
    # The whole campaign is one record set: each plane's poses after its one home.
    records = _measurement_set(records + more)
    assert records.n_homes == len(held) and records.n_poses == 12
