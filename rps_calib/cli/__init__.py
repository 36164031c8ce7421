"""The ``rps-calib`` command line (click).

Each topic lives in its own module and registers its commands on :data:`main`
in :func:`_register`; the modules are imported lazily so that ``--help`` stays
fast.
"""
import importlib

import click

#: Modules holding command groups/commands, each exporting ``COMMANDS``
#: (a list of click commands) to add to :data:`main`.
_COMMAND_MODULES = (
    'rps_calib.cli.kinematics_cmds',
    'rps_calib.cli.calibration_cmds',
    'rps_calib.cli.bag_cmds',
    'rps_calib.cli.system_cmds',
    'rps_calib.cli.demo_cmds',
    'rps_calib.cli.operator_cmds',
)


@click.group(context_settings={'help_option_names': ['-h', '--help']})
def main():
    """Measure, identify and verify the kinematics of a 3-RPS HIFU machine.

    Files, arguments and reports use millimetres and degrees.
    """


def _register():
    for name in _COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            continue
        for command in module.COMMANDS:
            main.add_command(command)


_register()
