# Parameters of the twin's joint_trajectory_controller node (obb_fabric_sim/joint_controller_node.py),
# the ros2_control-like FollowJointTrajectory server for `execute_via: follow_joint_trajectory`.
joint_trajectory_controller:
  ros__parameters:
    action_name: arm_controller/follow_joint_trajectory
    joint_names: [joint_1, joint_2, joint_3, joint_4, joint_5, joint_6]
    joint_states_topic: joint_states
    # Joint positions at start [rad].
    initial_positions: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    # Joint state rate and playing step [Hz].
    rate: 100.0
    # Deceleration of the stop after a cancel [rad/s^2].
    deceleration: 4.0
    # Largest distance of a goal's first point from the arm, per joint [rad].
    start_tolerance: 0.05
