# Parameters of the motion_monitor node (obb_fabric_planner/motion_monitor_node.py, issue 15,
# defined in obb_fabric_planner/monitor_params.py): re-predicts the running transport on
# every fabric box and splices a tail or a stop into the bridge's stream before a predicted
# contact. SI units.
motion_monitor:
  ros__parameters:
    # Predictor: a checkpoint path, 'rigid' or 'physics'; empty = the shipped
    # models/obb_transformer.pt.
    model: ''
    # Torch device of a learned model (one of cpu, cuda, auto).
    device: cpu
    # Torch CPU threads of a learned model in this node [count] (range 1 .. 64).
    threads: 1
    # Matrix products of a learned model (bfloat16, as fabric_predictor's rolling prediction: 0.5
    # mm from float32, faster with AMX) (one of float32, bfloat16).
    precision: bfloat16
    # Predicted d_min below which the monitor acts: 'calibrated' (the calibration file beside the
    # model, the planner's margin) or a number in metres.
    margin: calibrated
    # Margin when the model has no calibration file [m] (range 0.0 .. 1.0).
    configured_margin: 0.0156
    # From the camera frame to the splice point [s] (range 0.0 .. 2.0).
    lead_time: 0.1
    # Extra heights of the replanned tails [m].
    lifts: [0.02, 0.04, 0.07]
    # Times over which a tail reaches them [s].
    rise_times: [0.25]
    # Lowering of a lifted naive path onto its goal [s] (range 0.001 .. 10.0).
    fall_time: 0.6
    # Durations of the controlled stops [s].
    stop_times: [0.3, 0.6]
    # How far below the margin the predicted d_min of going on may fall before the monitor acts
    # (the scatter of a nominal motion's re-predictions) [m] (range 0.0 .. 1.0).
    tolerance: 0.006
    # With nothing predicted safe, how much better than going on an alternative must be predicted
    # [m] (range 0.0 .. 1.0).
    min_gain: 0.003
    # Largest endpoint acceleration of a tail (the bridge's limit) [m/s^2] (range 0.1 .. 100.0).
    max_acceleration: 15.0
    # Highest endpoint z of a tail, base_link [m].
    max_height: -0.7
    # A splice point later than where the arm is by less than this when the request leaves is
    # moved to it (BridgeParams.splice_margin: the bridge's queued and lead cycles and the
    # request's, 0.088 for its buffered default, 0.04 synchronous as in the twin) [s] (range
    # 0.0 .. 1.0).
    splice_margin: 0.088
    # The bridge's control cycle: the tails' sample period [s] (range 0.001 .. 0.1).
    cycle_period: 0.008
    # Observed boxes the predictor needs (L) [count] (range 1 .. 100).
    window: 5
    # Largest gap between consecutive boxes of one window, on the plan's clock [s] (range 0.001
    # .. 10.0).
    max_gap: 0.12
    # The plan being executed (PlannedTrajectory).
    trajectory_topic: planner/trajectory
    # Observed fabric boxes (FabricObb).
    obb_topic: fabric/obb
    # Endpoint states (EndpointState).
    endpoint_topic: robot/endpoint
    # Detected obstacles (ObstacleArray).
    obstacles_topic: obstacles
    # Every decision (MonitorDecision).
    decision_topic: planner/monitor
    # The bridge's SpliceTrajectory service.
    splice_service: splice_trajectory
    # Frame of plans, boxes, obstacles and tails.
    frame_id: base_link
