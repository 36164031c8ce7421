"""``rps-calib bag info|recover|export`` and ``rps-calib replay``: recorded campaigns.

Bags are rosbag2 (Jazzy, storage ``mcap``) directories; see :mod:`rps_calib.io.bag`.
"""
import json
import sys
import tempfile

import click

from rps_calib.cli.common import fail, FiniteFloatRange, FORCE_OPTION, OutputPath, staged_file
from rps_calib.io.bag import BagError, bag_info, export_csv, format_info, recover_bag


def _split_topics(values):
    topics = [t.strip() for value in values for t in value.split(',') if t.strip()]
    return topics or None


@click.group('bag')
def bag():
    """Inspect, repair and export recorded bags (rosbag2 MCAP directories)."""


@bag.command('info')
@click.argument('bag_dir', type=click.Path(file_okay=False, path_type=str))
@click.option('--json', 'as_json', is_flag=True, help='Print the summary as JSON.')
def info_command(bag_dir, as_json):
    """Print a bag's topics, message counts, duration and campaign metadata."""
    try:
        summary = bag_info(bag_dir)
    except (BagError, ValueError) as exc:
        fail(exc)
    click.echo(json.dumps(summary, indent=2) if as_json else format_info(summary))


@bag.command('recover')
@click.argument('bag_dir', type=click.Path(file_okay=False, path_type=str))
@click.option('--out', 'output', type=click.Path(path_type=str), default=None,
              help='Write the recovered bag to this new directory (default: repair in place, '
                   'keeping the damaged file as <file>.truncated).')
@click.option('--json', 'as_json', is_flag=True, help='Print the report as JSON.')
def recover_command(bag_dir, output, as_json):
    """Rebuild a valid bag (MCAP + metadata.yaml) from a recording killed before it closed.

    Keeps every message of every complete chunk and says how many it kept.
    """
    try:
        report = recover_bag(bag_dir, output)
    except BagError as exc:
        fail(exc)
    if as_json:
        click.echo(json.dumps({
            'bag': str(report.bag_dir), 'source': str(report.source), 'kept': report.kept,
            'per_topic': report.per_topic, 'was_complete': report.was_complete,
            'dropped_bytes': report.dropped_bytes,
            'backup': str(report.backup) if report.backup else None,
            'problem': report.problem}, indent=2))
    else:
        click.echo(report.summary())


@bag.command('export')
@click.argument('bag_dir', type=click.Path(file_okay=False, path_type=str))
@click.option('--csv', 'as_csv', is_flag=True, required=True,
              help='Export the measurement records as a measurement-set CSV '
                   '(plane_z,kind,s1,s2,s3,x,y in mm).')
@click.option('-o', '--out', 'output', type=OutputPath(dir_okay=False, path_type=str),
              default=None, help='CSV file to write (default: standard output).')
@click.option('--campaign', 'campaign_id', default=None,
              help='Only the records of this campaign id (default: all, in bag order).')
@FORCE_OPTION
def export_command(bag_dir, as_csv, output, campaign_id, force):
    """Write a bag's measurement records as the calibration's measurement-set CSV."""
    try:
        if output is None:
            with tempfile.TemporaryDirectory() as tmp:
                path = f'{tmp}/measurements.csv'
                export_csv(bag_dir, path, campaign_id)
                with open(path) as stream:
                    sys.stdout.write(stream.read())
        else:
            with staged_file(output) as tmp:
                records = export_csv(bag_dir, tmp, campaign_id)
            click.echo(f'wrote {len(records)} records ({records.n_homes} home, '
                       f'{records.n_poses} pose) to {output}', err=True)
    except (BagError, ValueError) as exc:
        fail(exc)


@click.command('replay')
@click.argument('bag_dir', type=click.Path(file_okay=False, path_type=str))
@click.option('--rate', type=FiniteFloatRange(min=0.0, min_open=True), default=1.0,
              show_default=True, help='Time scale: K times faster than recorded.')
@click.option('--topics', multiple=True,
              help='Topics to replay (repeat or separate by commas; default: all).')
@click.option('--wait-subscribers', type=click.IntRange(min=0), default=0, show_default=True,
              help='Before starting, wait until every replayed topic has this many '
                   'subscribers.')
@click.option('--wait-timeout', type=FiniteFloatRange(min=0.0), default=10.0,
              show_default=True, help='Seconds to wait for subscribers before giving up.')
@click.option('--linger', type=FiniteFloatRange(min=0.0), default=1.0, show_default=True,
              help='Seconds to keep publishers (and latched topics) alive after the last '
                   'message.')
def replay_command(bag_dir, rate, topics, wait_subscribers, wait_timeout, linger):
    """Republish a bag's messages live with their recorded QoS and timing scaled by RATE."""
    from rps_calib.nodes.replay import replay_bag
    try:
        summary = replay_bag(bag_dir, rate=rate, topics=_split_topics(topics),
                             wait_subscribers=wait_subscribers, wait_timeout=wait_timeout,
                             linger=linger, progress=lambda text: click.echo(text, err=True))
    except (BagError, ValueError, TimeoutError) as exc:
        fail(exc)
    click.echo(json.dumps(summary))


COMMANDS = [bag, replay_command]
