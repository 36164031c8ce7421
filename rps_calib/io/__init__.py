"""Files: machine files (YAML), MCAP bags (:mod:`rps_calib.io.bag`) and reports.

No ROS package: bags are written and read with ``mcap`` / ``mcap-ros2-support``.
"""
