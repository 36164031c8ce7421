"""ROS 2 nodes of rps_calib (thin rclpy plumbing over the ROS-free core).

One module per node (driver, kinematics_server, controller, calibration_server, recorder,
replay, operator_sim, ...), each with a ``main(args=None)`` console entry point, plus
the shared plumbing: :mod:`common` (parameters, ``--help``, ``main()``, QoS, single-goal
policy), :mod:`compat` (rclpy workarounds, future wait, client helper), :mod:`bag_ros`
(bag QoS and message classes) and :mod:`conversions` (messages <-> library objects).
"""
