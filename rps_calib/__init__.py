"""Kinematic calibration of a hybrid 5-DOF (3-RPS + X-Y table) HIFU machine.

The core modules (everything outside :mod:`rps_calib.nodes`) import no ROS
package; the ROS 2 nodes in :mod:`rps_calib.nodes` translate messages to calls
of the core.
"""
