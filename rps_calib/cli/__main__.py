"""``python -m rps_calib.cli``: the ``rps-calib`` command line."""
from rps_calib.cli import main

main()
