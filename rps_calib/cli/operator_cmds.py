"""``rps-calib operator``: the table-alignment console for a person at the machine."""
import click

from rps_calib.suite.names import normalize_namespace


@click.command('operator')
@click.option('--namespace', default='/', show_default=True,
              help='ROS namespace of the suite (rps-calib up --namespace).')
def operator(namespace):
    """Serve /rps/operator/align from this terminal: a person aligns the table.

    Shows each request (pose k of N, plane, home mark or measure) and the table position
    from the driver's encoders; arrow keys jog the table by the step (+/- change it), "x
    0.25" or "y -1" then Enter jogs by a typed increment (mm), Enter on an empty line
    confirms (the measurement is the encoder reading then, never a typed number), "a" then
    Enter refuses, Ctrl-C quits. Run it instead of the operator_sim node (rps-calib up
    --operator person): it exits 1 at once when another node already serves the align
    action.
    """
    try:
        namespace = normalize_namespace(namespace, field='--namespace')
    except ValueError as exc:
        raise click.UsageError(str(exc)) from None
    from rps_calib.nodes.operator_console import run_console
    raise SystemExit(run_console(namespace=namespace))


COMMANDS = [operator]
