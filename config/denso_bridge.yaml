# Parameters of the denso_bridge node, defined (unit, range, description) in obb_fabric_driver/bridge_params.py;
# test_driver_config checks this file against it. docs/driver.md.
denso_bridge:
  ros__parameters:
    # b-CAP address of the RC8, tcp|udp:ip:port. The bridge talks to this address only.
    # Default: fake_rc8 on loopback; a real cell sets its controller's IP here.
    controller: tcp:127.0.0.1:5007
    # Reply timeout of ordinary b-CAP calls [s] and UDP re-sends of them [count].
    timeout: 3.0
    retries: 5
    # Controller control cycle [s]: 8 ms on RC8/RC9 (DENSO's driver refuses any other).
    cycle_period: 0.008
    # Hard limit on one slvMove reply [s] (more is a fault: stop) and UDP re-sends within it.
    cycle_timeout: 0.05
    motion_retries: 3
    # E_BUF_FULL replies in a row tolerated (the pose is re-sent) [count].
    max_buf_full_retries: 25
    # Second address for the motion session (DENSO's driver: udp:ip:5007 beside tcp for
    # monitoring); empty: stream on `controller`.
    stream_connection: ''
    # Streamed pose type: P (Cartesian) or J (joints from the VS-087 model).
    pose_type: P
    # buffered (a cell's default): the bridge paces itself and keeps buffer_lead poses queued
    # (0x001), so it may be that many cycles late [count], and the robot lags as many; sync:
    # one pose per controller cycle (0x201), for a real-time host that never stalls a cycle.
    stream_mode: buffered
    buffer_lead: 6
    # Cycles the goal pose is held before leaving slave mode [count].
    settle_cycles: 3
    # Workspace box of the endpoint [m, base_link]: every streamed pose must lie inside.
    workspace_min: [-0.6, 0.0, -1.2]
    workspace_max: [0.6, 0.9, -0.7]
    # Endpoint limits of the resampled 8 ms stream [m/s], [m/s^2].
    max_speed: 1.5
    max_accel: 15.0
    # Largest distance of the first pose from the robot's position [m].
    start_tolerance: 0.001
    # Largest endpoint speed at the trajectory's last sample [m/s].
    end_speed: 0.01
    # Validate and report only, never move [bool].
    dry_run: false
    # Execute PlannedTrajectory messages from the topic (only those stamped after the bridge
    # started). Off: the planner publishes every plan there, also those planned without
    # `execute`; the action execute_trajectory is the command channel.
    execute_from_topic: false
    # @CURRENT_POSITION polling period while idle [s]; /robot/status period [s].
    poll_period: 0.1
    status_period: 1.0
    # Action feedback every this many cycles [count].
    feedback_every: 10
    trajectory_topic: planner/trajectory
    endpoint_topic: robot/endpoint
    status_topic: robot/status
    action_name: execute_trajectory
    frame_id: base_link
    # SpliceTrajectory service (issue 15): a new tail or a stop for the running goal, starting
    # at least splice_lead_cycles [count] after the next pose; a request waits at most
    # splice_timeout [s] for the stream to take it.
    splice_service: splice_trajectory
    splice_lead_cycles: 2
    splice_timeout: 0.5
