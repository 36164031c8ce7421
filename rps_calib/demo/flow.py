"""The main job end to end: calibrate a simulated machine through the node suite.

:func:`run_live` (``rps-calib demo``):

1. starts the node suite (driver on a simulated machine, the simulated
   operator, kinematics, controller, calibration server, recorder), each its
   own process, on a ROS domain of its own;
2. qualifies the measuring chain through ``/rps/qualify`` (:data:`QUALIFY_REPEATS`
   repeats; the calibration weighs with it) and runs the ISO 9283-style acceptance test
   ``/rps/acceptance_test`` with the nominal model: its measured pose accuracy AP on
   fixed test poses the calibration never sees is what a real machine can measure (the
   measuring plane, :data:`ACCEPTANCE_CYCLES` cycles per pose, to keep the demo short);
3. calibrates to a target (0.15 mm) through ``/rps/auto_calibrate`` with ``apply``
   while the recorder writes a bag: a 12-pose I-optimal start design, then batches
   chosen to shrink the predicted p95 of the grid maximum, one campaign extended batch
   by batch, until the target is proven; the controller validates the signed set and
   activates it (the demo fails if the target is not proven within the budget);
4. runs the acceptance test again with the calibrated model;
5. prints the before/after table (the machine being simulated, with the true focus
   error over docs/model.md's grid on both planes) and writes the report folder, with
   the acceptance report (``acceptance/``).

Optionally (``verification_poses`` > 0) a verification campaign of fresh random poses
through ``/rps/collect_measurements`` before and after the calibration adds held-out
residuals to the table (off by default: the acceptance test measures the same thing, on
fresh poses, and each campaign costs about 0.5 s a pose).

:func:`run_replay` (``rps-calib demo --replay BAG``) is the offline path:
the recorded bag's records are calibrated by the library, with every fourth
pose held out for verification, and scored against the true parameters kept
beside the bag (``truth.yaml``).

Only the driver and the simulated operator (its noise model) read the machine
file (they *are* the machine and its operator); the demo reads
it a second time, after the fact, solely to score against the truth.
"""
from dataclasses import dataclass
import json
import os
from pathlib import Path
import sys
import threading
import time

import numpy as np

from rps_calib.calibration.planning.design import random_design
from rps_calib.calibration.accuracy.evaluation import score_model
from rps_calib.calibration.identification.estimate import IdentificationOptions, identify
from rps_calib.calibration.accuracy.prediction import predict_fit
from rps_calib.handoff import ensure_key, load_key
from rps_calib.io.bag.campaign import read_measurements
from rps_calib.io.machine_file import load_machine_file
from rps_calib.io.quality_report import write_acceptance_report
from rps_calib.model.parameters import ParameterSet
from rps_calib.model.units import MM_PER_M
from rps_calib.suite.domain_lease import domain_for
from rps_calib.suite.process_group import ProcessGroup, system_specs
from rps_calib.calibration.accuracy.verification import holdout_residuals
from rps_calib.demo.summary import DemoSummary, Stage, verdict_lines, write_report

#: Measuring plane and gauge-block plane used by the campaigns, mm.
PLANES = (1015.0, 1215.0)
#: The demo's qualification and acceptance test over DDS: repeats, the plane tested and
#: cycles per pose (ISO 9283 asks 30, the product's quick mode 5; the demo keeps to the
#: least that gives an RP, on one plane: 5 poses x 2 cycles per test, before and after).
#: 12 repeats: the first 6 alignments of the demo machine's noise stream scatter by σ
#: 0.08 mm (true 0.2 mm), a noise floor under which the acceptance test reported a machine
#: RP that the simulated machine does not have.
QUALIFY_REPEATS = 12
ACCEPTANCE_PLANES = (1015.0,)
ACCEPTANCE_CYCLES = 2


@dataclass(frozen=True)
class DemoOptions:
    """Sizes and targets of one demo run.

    Attributes
    ----------
    machine : Path
        Machine file of the simulated machine (the driver's).
    out_dir : Path
        Report folder (created); logs and the bag go beneath it.
    auto_target_mm : float
        Accuracy the auto calibration (``/rps/auto_calibrate``) must prove on every
        plane, mm (its predicted p95 of the grid maximum).
    batch_size, pose_budget : int
        Poses per auto-calibration batch after the 12-pose start design; most poses.
        Each batch costs about 1-1.5 s besides its poses (fit, prediction, selection, a
        controller goal, a plane change) against about 0.5 s a pose, so batches of 10 beat
        6 (demo machine: 32 poses in 22 s against 36 poses in 28 s) for the few batches
        the demo needs.
    verification_poses : int
        Poses of each of the optional verification campaigns (0: none; else >= 2).
    time_scale : float
        Driver speed-up of simulated time (> 0).
    target_mm : float
        Pass mark: calibrated max true focus error on every plane, mm.
    seed : int
        Seed of the verification poses.
    namespace : str
        ROS namespace of the suite (absolute; ``/`` = the default names).
    """

    machine: Path
    out_dir: Path
    auto_target_mm: float = 0.15
    batch_size: int = 10
    pose_budget: int = 80
    verification_poses: int = 0
    time_scale: float = 100.0
    target_mm: float = 0.5
    seed: int = 1
    namespace: str = '/'


def check_out_dir(out_dir):
    """Refuse a report folder that holds anything (a previous run's bag, state, report).

    Raises
    ------
    ValueError
        Naming ``--out``, before anything is started: the recorder would refuse the
        bag directory only after the nodes had started and measured, and a previous
        run's controller state would be taken up again.
    """
    out = Path(out_dir)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ValueError(f'--out {out}: exists and is not an empty directory (a previous '
                         'run?); give a new folder or remove it')


def _say(line):
    print(line, file=sys.stderr, flush=True)


def interrupted(out_dir):
    """Say, after Ctrl-C stopped a live demo (its nodes stopped), what ``out_dir`` kept
    and how to run again."""
    out = Path(out_dir)
    kept = [f'{name} ({what})' for name, what in (
        ('logs', 'the node logs'), ('state', "the controller's state and hand-off key"),
        ('bags', 'the recorded bag, maybe cut short: rps-calib bag recover repairs it'))
        if (out / name).exists()]
    _say('demo: interrupted (Ctrl-C); the nodes are stopped, no report was written. '
         + (f'Kept in {out}: {", ".join(kept)}. ' if kept else '')
         + f'To run again give a new --out, or remove {out} first (rm -r {out}).')


def run_live(options):
    """Run the demo through the node suite, write its report into ``options.out_dir``;
    return the :class:`DemoSummary`.

    The suite runs on the user's ``ROS_DOMAIN_ID`` if set, else on one leased for the run
    (:mod:`rps_calib.suite.domain_lease`), so two demos never share a domain.
    """
    with domain_for() as (domain_id, leased):
        os.environ['ROS_DOMAIN_ID'] = str(domain_id)
        try:
            return _run_live(options, leased)
        finally:
            if leased:
                del os.environ['ROS_DOMAIN_ID']


def _run_live(options, leased):
    out = Path(options.out_dir)
    check_out_dir(out)
    out.mkdir(parents=True, exist_ok=True)
    key_file = ensure_key(out / 'state' / 'handoff.key')
    env = dict(os.environ)
    wall = {}
    specs = system_specs(key_file, out / 'state', out / 'bags', options.machine,
                         options.time_scale, env, options.namespace)
    group = ProcessGroup(specs, log_dir=out / 'logs', env=env)
    _say(f'demo: ROS_DOMAIN_ID={env["ROS_DOMAIN_ID"]} ({"leased" if leased else "yours"}), '
         f'namespace {options.namespace}, node logs in {out / "logs"}')
    with group:
        launched = time.monotonic()
        group.start()
        # rclpy and the client are imported while the nodes start.
        from rps_calib.demo import client as ros
        from rps_calib.nodes.conversions import record_from_msg
        # The verification designs (if any) are computed while the nodes start.
        verify = options.verification_poses > 0
        if verify:
            rng = np.random.default_rng(options.seed)
            verify_before = random_design(options.verification_poses, PLANES, rng)
            verify_after = random_design(options.verification_poses, PLANES, rng)
        records_before = records_after = None
        ros.init(sigint=False)          # Ctrl-C: KeyboardInterrupt here, then cleanup
        client = ros.DemoClient(progress=_say, key=load_key(key_file),
                                namespace=options.namespace)
        try:
            client.wait_ready(timeout=60.0)
            nominal_msg = client.active_parameters()
            nominal = ros.parameter_set_from_message(nominal_msg)
            wall['start suite'] = time.monotonic() - launched

            _say(f'demo: qualifying the measuring chain ({QUALIFY_REPEATS} repeats) and '
                 f'acceptance test of the active model {nominal_msg.id} over DDS')
            start = time.monotonic()
            qualification = client.qualify(QUALIFY_REPEATS)
            wall['qualification'] = time.monotonic() - start
            start = time.monotonic()
            acceptance = {'nominal model (before calibration)': client.acceptance_test(
                ACCEPTANCE_PLANES, ACCEPTANCE_CYCLES)}
            wall['acceptance before'] = time.monotonic() - start

            if verify:
                _say(f'demo: verification campaign with the active model '
                     f'{nominal_msg.id} ({len(verify_before)} poses)')
                start = time.monotonic()
                records_before, _ = client.collect('verify-before', verify_before)
                wall['verification before'] = time.monotonic() - start

            _say(f'demo: auto calibration to {options.auto_target_mm:g} mm through '
                 f'/rps/auto_calibrate (batches of {options.batch_size} poses on '
                 f'{len(PLANES)} planes, budget {options.pose_budget}), recording a bag')
            start = time.monotonic()
            bag = client.start_recording('calibration')
            result, records_cal = client.auto_calibrate(
                options.auto_target_mm, apply=True, pose_budget=options.pose_budget,
                batch_size=options.batch_size)
            client.stop_recording()
            wall['auto calibration'] = time.monotonic() - start
            report = json.loads(result.report_json)
            _say(f'demo: auto calibration {"proven" if result.proven else "NOT proven"} with '
                 f'{result.poses} poses in {len(report["batches"])} fits, '
                 f'{wall["auto calibration"]:.1f} s'
                 + ('' if result.proven else f': {result.error_string}'))
            if not result.proven:
                raise RuntimeError(f'demo: the auto calibration did not prove '
                                   f'{options.auto_target_mm:g} mm: {result.error_string}')
            calibrated_msg = client.active_parameters(not_id=nominal_msg.id, timeout=20.0)
            calibrated = ros.parameter_set_from_message(calibrated_msg)

            if verify:
                _say(f'demo: verification campaign with the new model {calibrated_msg.id}')
                start = time.monotonic()
                records_after, _ = client.collect('verify-after', verify_after)
                wall['verification after'] = time.monotonic() - start

            _say(f'demo: acceptance test of the new model {calibrated_msg.id} over DDS')
            start = time.monotonic()
            acceptance['calibrated model (after calibration)'] = client.acceptance_test(
                ACCEPTANCE_PLANES, ACCEPTANCE_CYCLES)
            wall['acceptance after'] = time.monotonic() - start
            dead = {node.name: node.returncode for node in group.poll()}
        finally:
            client.close()
            ros.shutdown()
        if dead:
            raise RuntimeError(f'demo: nodes died during the run (exit codes {dead}); '
                               f'see the logs in {out / "logs"}')
        # The nodes stop (SIGINT; their clean shutdown takes about 2 s) while the report is
        # made; leaving the group stops whatever is left.
        stopper = threading.Thread(target=group.stop, name='demo-stop-nodes')
        stopper.start()
        start = time.monotonic()
        try:
            machine = load_machine_file(options.machine)
            truth = machine.parameters
            _acceptance(machine, qualification, acceptance, out / 'acceptance')
            predicted = [{'plane_z': z * MM_PER_M, 'p50': a * MM_PER_M, 'p95': b * MM_PER_M}
                         for z, a, b in zip(result.planes, result.predicted_p50,
                                            result.predicted_p95)]
            std = record_from_msg(result.parameters).std_devs
            fit = report['fit']
            auto = {'target_mm': options.auto_target_mm, 'proven': bool(result.proven),
                    'campaign_id': result.campaign_id, 'poses': int(result.poses),
                    'records': int(result.records), 'batch_size': options.batch_size,
                    'pose_budget': options.pose_budget,
                    'wall_time_s': wall['auto calibration'], 'batches': report['batches']}
            tests = list(acceptance.values())
            measured = {
                'qualification (/rps/qualify)':
                    f'{qualification["repeats"]} repeats of one pose',
                'acceptance tests (/rps/acceptance_test)': (
                    f'before and after: {len(tests[0]["poses"])} poses on plane(s) '
                    + ', '.join(f'{z:g}' for z in ACCEPTANCE_PLANES)
                    + f' mm x {tests[0]["cycles"]} cycles each (ISO 9283 asks 30); AP = '
                    'measured pose accuracy on those fixed poses, which the calibration '
                    'never saw'),
                'acceptance verdict before': tests[0]['findings']['summary'],
                'acceptance verdict after': tests[1]['findings']['summary'],
                'auto calibration (/rps/auto_calibrate)': f'{int(result.poses)} poses',
                'verification campaigns': (
                    f'{options.verification_poses} fresh random poses before and after'
                    if verify else 'none (--verify-poses 0)'),
                'true error': 'simulation only: the driver\'s true parameters over '
                              'docs/model.md\'s grid, not measured',
                'time scale': f'{options.time_scale:g} (the simulated actuators run that '
                              'much faster than real time)',
            }
            summary = DemoSummary(
                before=Stage('nominal', nominal_msg.id,
                             holdout_residuals(nominal, records_before) if verify else None,
                             score_model(truth, nominal), acceptance=tests[0]),
                after=Stage('calibrated', calibrated_msg.id,
                            holdout_residuals(calibrated, records_after) if verify else None,
                            score_model(truth, calibrated), predicted, acceptance=tests[1]),
                target_mm=options.target_mm, parameters=calibrated.to_dict(),
                std={} if std is None else ParameterSet.from_vector(std).to_dict(),
                truth=truth.to_dict(),
                calibration=_calibration_figures(
                    len(records_cal), fit['iterations'], result.rms_residual * MM_PER_M,
                    fit['condition_number'], fit['unidentifiable'], fit['rejected']),
                bag=str(bag), wall_time=wall, auto=auto, measured=measured)
            # (the plots of report.md after this, still while the nodes stop, are not in it)
            wall['scores and acceptance report (nodes stopping)'] = time.monotonic() - start
            write_report(summary, out)
        finally:
            stopper.join()
    return summary


def run_replay(bag_dir, out_dir, truth_path=None, target_mm=0.5, holdout_every=4):
    """Calibrate from a recorded bag offline; return the :class:`DemoSummary`.

    Parameters
    ----------
    bag_dir : Path
        Bag directory with ``/rps/measurements``.
    out_dir : Path
        Report folder.
    truth_path : Path, optional
        True parameter YAML of the simulated machine (default: ``truth.yaml``
        beside the bag, or in it).
    holdout_every : int
        Every k-th pose record is held out of the fit and used for verification.
    """
    bag_dir = Path(bag_dir)
    truth_path = Path(truth_path) if truth_path else _find_truth(bag_dir)
    truth = ParameterSet.from_yaml(truth_path)
    start = time.monotonic()
    records = read_measurements(bag_dir)
    pose = np.flatnonzero(records.is_pose)
    held = np.zeros(len(records), bool)
    held[pose[holdout_every - 1::holdout_every]] = True
    fit = records.select(~held)
    verify = records.select(held | records.is_home)
    _say(f'demo: calibrating {fit.n_poses} poses of {bag_dir} offline, '
         f'{verify.n_poses} held out')

    def progress(iteration, cost, rms):
        _say(f'  LM iteration {iteration}: cost {cost:.6g} mm^2, RMS residual {rms:.4f} mm')
        return True

    result = identify(fit, IdentificationOptions(predict_accuracy=False), callback=progress)
    if not result.success:
        raise RuntimeError(f'calibration of {bag_dir} failed: {result.message}')
    predicted = [{'plane_z': p.plane_z, 'p50': p.p50, 'p95': p.p95}
                 for p in predict_fit(result, fit, planes=PLANES).planes]
    nominal = ParameterSet.nominal()
    return DemoSummary(
        before=Stage('nominal', 'nominal', holdout_residuals(nominal, verify),
                     score_model(truth, nominal)),
        after=Stage('calibrated', f'replay:{bag_dir.name}',
                    holdout_residuals(result.parameters, verify),
                    score_model(truth, result.parameters), predicted),
        target_mm=target_mm, parameters=result.parameters.to_dict(), std=result.std_dict(),
        truth=truth.to_dict(), calibration=_calibration_figures(
            result.n_records, result.iterations, result.rms_xy, result.condition_number,
            [d['expression'] for d in result.unidentifiable],
            [d['label'] for d in result.rejected]),
        bag=str(bag_dir), wall_time={'calibration': time.monotonic() - start})


def _find_truth(bag_dir):
    for candidate in (bag_dir / 'truth.yaml', bag_dir.parent / f'{bag_dir.name}.truth.yaml',
                      bag_dir.parent / 'truth.yaml'):
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f'{bag_dir}: no truth.yaml in or beside the bag; give --truth')


def _acceptance(machine, qualification, tests, directory):
    """Write the report of the acceptance tests run over DDS and print what each proves.

    ``qualification``: the controller's (dict, mm); ``tests``: label -> the
    ``/rps/acceptance_test`` result's report (mm).
    """
    path = write_acceptance_report(tests, directory, [
        f'over DDS on the simulated machine {machine.source} (true figures: the driver\'s '
        f'ground truth)', f'qualification {qualification["id"]} (/rps/qualify): alignment σ '
        f'{qualification["alignment_noise_mm"]:.3f} mm, probe σ '
        f'{qualification["probe_repeatability_mm"]:.4f} mm ({qualification["repeats"]} '
        'repeats)'])
    for label, test in tests.items():   # one line each; the worst pose's details: report
        _say(f'demo: acceptance, {label}: {test["findings"]["summary"]}')
    _say(f'demo: acceptance report {path}')


def _calibration_figures(records, iterations, rms_xy, condition_number, unidentifiable,
                         rejected):
    """The fit's headline figures for the report, from the live or the offline fit (mm)."""
    return {'records': records, 'iterations': iterations, 'rms residual xy (mm)': rms_xy,
            'condition number': condition_number, 'unidentifiable': list(unidentifiable),
            'rejected records': list(rejected)}


def finish(summary, out_dir, written=False):
    """Print the table, write the report (unless ``written``: :func:`run_live` writes it
    while the nodes stop); return the process exit status (0 = passed)."""
    path = Path(out_dir) / 'report.md' if written else write_report(summary, out_dir)
    print(summary.table_text())
    print(f'report: {path}')
    if summary.bag:
        print(f'bag: {summary.bag}')
    for line in verdict_lines(summary):
        print(line)
    return 0 if summary.passed else 1
