"""``rps-calib demo``: calibrate a simulated machine end to end and prove the gain."""
from datetime import datetime
from pathlib import Path
import sys

import click

from rps_calib.cli.common import default_machine_file, fail, FiniteFloatRange, OutputPath, SEED
from rps_calib.io.machine_file import load_machine_file
from rps_calib.suite.names import normalize_namespace


@click.command()
@click.option('--machine', type=click.Path(exists=True, dir_okay=False, path_type=Path),
              default=None, help='Machine file of the simulated machine '
              '(default: config/machine_demo.yaml).')
@click.option('--replay', type=click.Path(exists=True, file_okay=False, path_type=Path),
              default=None, help='Offline path: calibrate from this recorded bag instead.')
@click.option('--truth', type=click.Path(exists=True, dir_okay=False, path_type=Path),
              default=None, help='With --replay: true parameters (default: truth.yaml '
              'beside the bag).')
@click.option('--out', 'out_dir', type=OutputPath(file_okay=False, path_type=Path,
                                                  refuse_existing=False),
              default=None, help='Report folder (default: out/demo-<time>).')
@click.option('--auto-target', 'auto_target_mm', default=0.15, show_default=True,
              type=FiniteFloatRange(min=0.0, min_open=True),
              help='Accuracy the auto calibration must prove (predicted p95 of the grid '
                   'maximum focus error on every plane), mm.')
@click.option('--batch', 'batch_size', default=10, show_default=True,
              type=click.IntRange(1, 50), help='Poses per auto-calibration batch.')
@click.option('--budget', 'pose_budget', default=80, show_default=True,
              type=click.IntRange(13, 10000), help='Most poses of the auto calibration.')
@click.option('--verify-poses', default=0, show_default=True, type=click.IntRange(0, 200),
              help='Poses of each optional verification campaign before and after the '
                   'calibration (0: none; else at least 2).')
@click.option('--time-scale', default=100.0, show_default=True,
              type=FiniteFloatRange(min=0.1, max=1000.0),
              help='Speed-up of the simulated actuators.')
@click.option('--target', 'target_mm', default=0.5, show_default=True,
              type=FiniteFloatRange(min=0.0, min_open=True),
              help='Pass mark: calibrated max true focus error on every plane, mm.')
@click.option('--seed', default=1, show_default=True, type=SEED,
              help='Seed of the verification poses.')
@click.option('--namespace', default='/', show_default=True,
              help='ROS namespace of the suite the demo starts and talks to.')
def demo(machine, replay, truth, out_dir, auto_target_mm, batch_size, pose_budget,
         verify_poses, time_scale, target_mm, seed, namespace):
    """Calibrate a simulated machine through the node suite; print before/after.

    Exits 1 if the calibrated accuracy misses the target.
    """
    try:
        namespace = normalize_namespace(namespace, field='--namespace')
    except ValueError as exc:
        raise click.UsageError(str(exc)) from None
    if replay is None:
        # Checked before any node starts: the driver would die on it, late, in its log.
        try:
            load_machine_file(machine or default_machine_file())
        except (OSError, ValueError) as exc:
            fail(exc, '--machine')
    from rps_calib.demo import flow

    if verify_poses == 1:
        raise click.BadParameter('1: 0 (none) or at least 2 poses', param_hint='--verify-poses')
    out_dir = out_dir or Path('out') / datetime.now().strftime('demo-%Y%m%d-%H%M%S')
    try:
        flow.check_out_dir(out_dir)
    except ValueError as exc:
        raise click.UsageError(str(exc)) from None
    if replay is not None:
        sys.exit(flow.finish(flow.run_replay(replay, out_dir, truth, target_mm), out_dir))
    options = flow.DemoOptions(machine=(machine or default_machine_file()).resolve(),
                               out_dir=out_dir.resolve(), auto_target_mm=auto_target_mm,
                               batch_size=batch_size, pose_budget=pose_budget,
                               verification_poses=verify_poses, time_scale=time_scale,
                               target_mm=target_mm, seed=seed, namespace=namespace)
    try:
        summary = flow.run_live(options)
    except KeyboardInterrupt:
        flow.interrupted(out_dir)
        sys.exit(130)
    sys.exit(flow.finish(summary, out_dir, written=True))


COMMANDS = [demo]
