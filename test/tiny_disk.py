"""Shared pytest helper: a tiny tmpfs that a test fills to get real ENOSPC, never the real disk.

``with tiny_disk(tmp_path / 'disk') as disk:`` mounts a tmpfs of ``size`` bytes there (root
only: the test is skipped where ``mount`` is not permitted) and unmounts it at the end;
``disk.fill()`` writes a filler file until the file system is full, ``disk.free()`` removes
it.
"""
from contextlib import contextmanager
import errno
import os
from pathlib import Path
import subprocess

import pytest


class Disk:
    """A mounted tmpfs (see the module docstring)."""

    def __init__(self, path):
        self.path = Path(path)
        self.filler = self.path / 'filler'

    def fill(self):
        """Write the filler until ENOSPC (blocks, then bytes); return its size, bytes."""
        fd = os.open(self.filler, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600)
        try:
            for block in (b'\0' * 4096, b'\0'):
                try:
                    while True:
                        os.write(fd, block)
                except OSError as exc:
                    assert exc.errno == errno.ENOSPC, exc
        finally:
            os.close(fd)
        return self.filler.stat().st_size

    def free(self):
        """Remove the filler."""
        self.filler.unlink(missing_ok=True)


@contextmanager
def tiny_disk(path, size=256 * 1024):
    """Mount a tmpfs of ``size`` bytes at ``path`` for the ``with`` block (skip if not root)."""
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0:
        pytest.skip('mounting a tmpfs needs root')
    run = subprocess.run(['mount', '-t', 'tmpfs', '-o', f'size={int(size)},mode=0700',
                          'tmpfs', str(path)], capture_output=True, text=True)
    if run.returncode != 0:
        pytest.skip(f'cannot mount a tmpfs: {run.stderr.strip()}')
    try:
        yield Disk(path)
    finally:
        subprocess.run(['umount', '-l', str(path)], check=False)
