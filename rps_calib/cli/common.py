"""What every ``rps-calib`` command shares: the bad-input error, JSON and progress output.

Bad input (an unreadable or malformed file, a value beyond its bound) exits with status 2
and one line naming the field and the limit, the same status click gives a bad option.
"""
import json
import math
import os
from pathlib import Path

import click

#: The demo's simulated machine in the checkout (the sources are used in place).
_CHECKOUT_MACHINE = Path(__file__).resolve().parents[2] / 'config' / 'machine_demo.yaml'


def default_machine_file():
    """``config/machine_demo.yaml`` of this checkout, whatever the working directory.

    Outside a checkout (a plain colcon install), the copy in the package's share
    directory.
    """
    if _CHECKOUT_MACHINE.is_file():
        return _CHECKOUT_MACHINE
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory('rps_calib')) / 'config' / 'machine_demo.yaml'
    except (ImportError, LookupError):
        return _CHECKOUT_MACHINE


class InputError(click.ClickException):
    """Bad input for a command: ``Error: <message>`` on stderr, exit status 2."""

    exit_code = 2


class FiniteFloatRange(click.FloatRange):
    """``click.FloatRange`` that also refuses NaN and infinities (click lets NaN through)."""

    def convert(self, value, param, ctx):
        number = super().convert(value, param, ctx)
        if not math.isfinite(number):
            self.fail(f'{number} is not a finite number.', param, ctx)
        return number


class OutputPath(click.Path):
    """A file or folder a command will write: checked before any work is done.

    A file's folder must exist and be writable (an existing file is replaced); a folder
    may be new, and then its nearest existing parent must be a writable folder. So a
    command that would fail to write its result fails at once and writes nothing.
    """

    def convert(self, value, param, ctx):
        converted = super().convert(value, param, ctx)
        path = Path(converted)
        if path.exists():
            target = path
        elif self.file_okay:
            target = path.parent if str(path.parent) else Path('.')
            if not target.is_dir():
                self.fail(f'no folder {str(target)!r} to write {str(path)!r} in.', param, ctx)
        else:
            target = path
            while not target.exists():
                target = target.parent
            if not target.is_dir():
                self.fail(f'{str(target)!r} is not a folder: cannot create {str(path)!r}.',
                          param, ctx)
        if not os.access(target, os.W_OK):
            self.fail(f'{str(target)!r} is not writable.', param, ctx)
        return converted


#: A random seed: numpy takes only integers >= 0.
SEED = click.IntRange(min=0)


def fail(exc, what=None):
    """Raise :class:`InputError` for ``exc``, prefixed with ``what:`` when given."""
    raise InputError(f'{what}: {exc}' if what else str(exc)) from None


def echo_json(data):
    """Print one JSON document on standard output."""
    click.echo(json.dumps(data, indent=2))


def progress(text):
    """Print one progress line on standard error."""
    click.echo(text, err=True)


def parse_planes(text):
    """Plane heights (mm) from a comma-separated list, for a click callback."""
    try:
        planes = tuple(float(z) for z in text.split(',') if z.strip())
    except ValueError:
        raise click.BadParameter(f'{text!r} is not a comma-separated list of heights (mm)')
    if not planes:
        raise click.BadParameter('give at least one plane height (mm)')
    bad = [z for z in planes if not (math.isfinite(z) and z > 0.0)]
    if bad:
        raise click.BadParameter(f'plane height {bad[0]:g} mm: heights must be finite and > 0')
    return planes
