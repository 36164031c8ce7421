"""The ``rps-calib`` command line (click).

Each topic lives in its own module and registers its commands on :data:`main`
in :func:`_register`. A command module that fails to import fails the command
line (no command disappears silently); what is slow to import (ROS,
matplotlib) is imported inside the commands that need it.
"""
import importlib

import click

from rps_calib.cli.common import InputError


class _Main(click.Group):
    """The command group; a file that cannot be read or written is bad input (exit 2)."""

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except OSError as exc:
            raise InputError(str(exc)) from None


#: Modules holding command groups/commands, each exporting ``COMMANDS``
#: (a list of click commands) to add to :data:`main`.
_COMMAND_MODULES = (
    'rps_calib.cli.kinematics_cmds',
    'rps_calib.cli.calibration_cmds',
    'rps_calib.cli.bag_cmds',
    'rps_calib.cli.system_cmds',
    'rps_calib.cli.demo_cmds',
    'rps_calib.cli.operator_cmds',
    'rps_calib.cli.quality_cmds',
    'rps_calib.cli.sequential_cmds',
    'rps_calib.cli.live_cmds',
)


@click.group(cls=_Main, context_settings={'help_option_names': ['-h', '--help']})
def main():
    """Measure, identify and verify the kinematics of a 3-RPS HIFU machine.

    Files, arguments and reports use millimetres and degrees.
    """


def _register():
    for name in _COMMAND_MODULES:
        for command in importlib.import_module(name).COMMANDS:
            main.add_command(command)


_register()
