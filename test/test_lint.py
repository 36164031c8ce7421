"""flake8 with the ament settings (setup.cfg [flake8]) over the Python sources."""
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
#: Directories linted, relative to the repository root.
LINT_PATHS = ('rps_calib', 'test', 'bench')


def test_flake8():
    paths = [p for p in LINT_PATHS if (ROOT / p).is_dir()]
    run = subprocess.run([sys.executable, '-m', 'flake8', *paths], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, f'flake8 found problems:\n{run.stdout}{run.stderr}'
