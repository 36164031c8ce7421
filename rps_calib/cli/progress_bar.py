"""A progress bar on standard error for ``rps-calib live campaign``."""
import sys

import click


class ProgressBar:
    """A progress bar on standard error from CollectMeasurements feedback (one line per
    pose when standard error is not a terminal)."""

    WIDTH = 30

    def __init__(self):
        self.tty = sys.stderr.isatty()
        self.last, self.count, self.seen = None, 1, set()

    def update(self, fb):
        """Draw the bar for one feedback: the poses seen before the current one are done
        (the controller measures plane by plane, so indices do not come in order)."""
        self.count = max(int(fb.pose_count), 1)
        self.seen.add(int(fb.pose_index))
        self._draw(min(len(self.seen - {int(fb.pose_index)}), self.count), fb.status)

    def _draw(self, done, status):
        filled = round(self.WIDTH * done / self.count)
        line = (f'[{"#" * filled}{"." * (self.WIDTH - filled)}] {done}/{self.count} '
                f'{status}')[:120]
        if line == self.last:
            return
        self.last = line
        click.echo(('\r' + line.ljust(120)) if self.tty else line, err=True,
                   nl=not self.tty)

    def close(self, missing):
        """The last bar: every pose done but the ``missing`` ones."""
        if self.last is not None:
            self._draw(self.count - missing, 'done' if not missing else f'{missing} missing')
            click.echo('', err=True, nl=self.tty)
