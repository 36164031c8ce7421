"""ROS 2 nodes of rps_calib (thin rclpy plumbing over the ROS-free core).

One module per node (driver, kinematics_server, controller, calibration_server, recorder,
replay), each with a ``main(args=None)`` console entry point, plus :mod:`conversions`
(messages <-> library objects) shared between them.
"""
