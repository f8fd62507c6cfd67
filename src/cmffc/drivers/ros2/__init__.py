"""ROS 2 (cmffc[ros2]): a cmffc node that drives a ros2_control arm, and an emulated arm.

The node (`cmffc.drivers.ros2.client`) reads ``sensor_msgs/JointState`` and
``geometry_msgs/WrenchStamped`` and sends joint positions to a
``forward_position_controller`` (``std_msgs/Float64MultiArray``) or a one-point
``trajectory_msgs/JointTrajectory``; each joint state is one control cycle. The emulator
(`cmffc.drivers.ros2.emulator`) plays the arm: the scenario's plant publishes the states
and the wrench, and takes the commands, in lock-step or on the real clock.
"""
