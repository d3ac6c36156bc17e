# Parameters of the transport_planner node (obb_fabric_planner/transport_planner_node.py).
# Geometry defaults are the paper's (obb_fabric/cell_geometry.py, section V); SI units.
transport_planner:
  ros__parameters:
    # Predictor: in_process (the model below) or service (predict_fabric_motion).
    predictor_mode: in_process
    # In-process predictor: a checkpoint path, 'rigid' or 'physics'; empty = the shipped
    # models/obb_transformer.pt, else rigid.
    model: ''
    device: cpu
    # torch CPU threads of an in-process model [count].
    threads: 2
    # layers of an in-process model: float32 or bfloat16 (several times faster with AMX).
    precision: float32
    service_name: predict_fabric_motion
    # Observed boxes the service's predictor needs (L) [count] and per-request timeout [s].
    service_window: 5
    service_timeout: 10.0
    action_name: plan_transport
    # Driver action a plan goes to when a goal asks to execute it, and its time limit [s].
    execute_action: execute_trajectory
    execute_timeout: 60.0
    obstacles_topic: obstacles
    obb_topic: fabric/obb
    endpoint_topic: robot/endpoint
    trajectory_topic: planner/trajectory
    path_topic: planner/path
    markers_topic: planner/markers
    frame_id: base_link
    # Control points of a 2D plan: 'scene' searches a box from the scene coarse to fine (x over
    # the whole path, lift up to 40 mm above the naive path's height); 'paper' the fixed grid
    # below (Table III).
    search: scene
    # With no predicted-safe candidate: 'naive' sends the naive lift-move-lower path (it clears
    # every top by d*_min with the fabric hanging still), 'naive_checked' only when it is also
    # predicted safe, 'fail' sends nothing.
    on_no_safe_candidate: naive
    # Scene search: candidates whose peak endpoint acceleration exceeds this are left out
    # [m/s^2] (the driver bridge's max_accel).
    max_acceleration: 15.0
    # Paper grid, search area ABCD (eq. 10): control-point x range [m] and highest lift above
    # p_s^z [m]; grid steps [m] (the paper: 0.1 m and 0.02 m, 25 candidates); also the 3D box.
    search_x_min: -0.15
    search_x_max: 0.25
    search_lift: 0.08
    search_dx: 0.1
    search_dz: 0.02
    # 3D (start and goal at different y or z): y step between p_s^y and p_g^y [m]; x range,
    # lift and the other steps as above.
    search_dy: 0.05
    # Endpoint x velocity at the control point v_c^x [m/s] (negative: towards the goal).
    control_velocity_x: -0.8
    # Margin of goals that give none: 'calibrated' reads the calibration file beside the model
    # checkpoint (models/obb_transformer.calibration.json: the split-conformal margin at its
    # risk alpha, docs/planner.md); a model without one falls back, with a warning, to
    # clearance_threshold; 'configured' always uses clearance_threshold.
    clearance: calibrated
    # Configured safety margin d*_min [m] (the paper: 15.6 mm, twice the largest std of observed
    # d_min).
    clearance_threshold: 0.0156
    # Prediction continues this long after the robot stops at the goal [s].
    settle_time: 0.5
    # Candidates per predictor call, 0 = all at once (feedback comes per call) [count].
    batch_size: 0
    # Stop predicting a candidate once its predicted d_min is at or below d*_min (more steps can
    # only lower it): the same plan with fewer predictions; its d_min is then an upper bound.
    prune: true
    # Evaluate the candidates shortest first and stop after the first chunk (batch_size, or 1
    # then doubling) holding a safe one: the same plan with fewer predictions (false: all of
    # them, as the paper).
    early_stop: true
    # Sample rate of the published plan [Hz] (the RC8's 8 ms slave-mode cycle).
    command_rate: 125.0
    # Refuse to plan when no obstacle is known (the goal gives none, /obstacles has none).
    require_obstacles: true
    # Oldest observed box still used as the initial state [s]; 0 = any age.
    observation_max_age: 2.0
    # Goals waiting while one is planned; more are rejected [count].
    max_queued_goals: 100
    multi_dof_topic: planner/multi_dof_trajectory
    # How a goal's `execute` runs the plan: execute_trajectory (the DENSO bridge) or
    # follow_joint_trajectory (a ros2_control joint trajectory controller, the action below;
    # joints from the VS-087's inverse kinematics, seeded from joint_states).
    execute_via: execute_trajectory
    follow_joint_trajectory_action: arm_controller/follow_joint_trajectory
    joint_names: [joint_1, joint_2, joint_3, joint_4, joint_5, joint_6]
    joint_states_topic: joint_states
