"""What every ``rps-calib`` command shares: the bad-input error, JSON and progress output.

Bad input (an unreadable or malformed file, a value beyond its bound) exits with status 2
and one line naming the field and the limit, the same status click gives a bad option.

Outputs: one policy for every writer. An existing output (a file, or a folder that is not
empty) is refused with exit 2 naming it, unless the command's ``--force`` is given; and an
output is written beside its place first and moved there whole (:func:`staged_file`,
:func:`staged_dir`), so a failed or interrupted command never leaves a half-written one.
"""
import contextlib
import json
import math
import os
from pathlib import Path
import shutil

import click

from rps_calib.handoff.parameter_store import fsync_path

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

    A file's folder must exist and be writable; a folder may be new, and then its nearest
    existing parent must be a writable folder. An existing file, or a folder that is not
    empty, is refused unless the command's ``--force`` (:data:`FORCE_OPTION`, read before
    the other options) is given; ``refuse_existing=False`` leaves that to the command (the
    demo refuses a used folder outright). So a command that would fail to write its result,
    or would overwrite one, fails at once and writes nothing.
    """

    def __init__(self, *args, refuse_existing=True, **kwargs):
        super().__init__(*args, **kwargs)
        self.refuse_existing = refuse_existing

    def convert(self, value, param, ctx):
        converted = super().convert(value, param, ctx)
        path = Path(converted)
        if path.exists():
            used = not path.is_dir() or any(path.iterdir())
            if self.refuse_existing and used and not (ctx and ctx.params.get('force')):
                self.fail(f'{str(path)!r} exists; give --force to overwrite it.', param, ctx)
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


#: ``--force`` of a command with :class:`OutputPath` options (eager: read before them).
FORCE_OPTION = click.option('--force', is_flag=True, is_eager=True,
                            help='Overwrite existing outputs (default: refuse them).')


@contextlib.contextmanager
def staged_file(path):
    """Yield a temporary path beside ``path`` (same suffix) for a writer to fill.

    On success the file is synced and moved onto ``path`` in one step (``os.replace``);
    on any failure it is removed and ``path`` keeps what it had.
    """
    path = Path(path)
    tmp = path.with_name(f'.{path.stem}.{os.getpid()}.tmp{path.suffix}')
    try:
        yield str(tmp)
        fsync_path(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


class StagedDir:
    """A temporary folder beside an output folder (see :func:`staged_dir`)."""

    def __init__(self, tmp, final):
        self.path, self.final = str(tmp), Path(final)

    def moved(self, inner):
        """Where ``inner`` (a path in the temporary folder) is once the folder is moved."""
        return str(self.final / Path(inner).relative_to(self.path))


@contextlib.contextmanager
def staged_dir(path):
    """Yield a :class:`StagedDir` beside the folder ``path`` for a writer to fill.

    On success it becomes ``path``; an existing ``path`` (allowed by ``--force``) is
    replaced whole, not merged. On any failure it is removed and ``path`` is untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f'.{path.name}.{os.getpid()}.tmp')
    old = path.with_name(f'.{path.name}.{os.getpid()}.old')
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        yield StagedDir(tmp, path)
        if path.exists():
            os.replace(path, old)
        os.replace(tmp, path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.rmtree(old, ignore_errors=True)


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
