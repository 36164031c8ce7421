"""``rps-calib demo``: the main job end to end (see :mod:`rps_calib.demo.flow`)."""
