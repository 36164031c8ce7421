"""Kinematic calibration of a hybrid 5-DOF (3-RPS + X-Y table) HIFU machine.

Subpackages by layer, each importing only the ones before it (``test/test_layering.py``):
:mod:`~rps_calib.model` (geometry, the 21 error parameters, kinematics, Jacobians),
:mod:`~rps_calib.calibration` (measurements, designs, simulation, identification,
evaluation), :mod:`~rps_calib.handoff`, :mod:`~rps_calib.io` (machine files, bags,
reports), :mod:`~rps_calib.suite` (the node processes); then the applications:
:mod:`~rps_calib.nodes` (ROS 2 nodes translating messages to library calls),
:mod:`~rps_calib.cli` and :mod:`~rps_calib.demo`. Only ``nodes`` and ``demo`` import
ROS. The model is ``docs/model.md``.
"""
