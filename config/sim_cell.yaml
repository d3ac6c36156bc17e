# sim_cell: the digital twin as a live robot cell (docs/digital-twin.md).
# Every parameter is declared, with its description and unit, in obb_fabric_sim/sim_cell_node.py.
sim_cell:
  ros__parameters:
    # fabric: A, B, C, D (paper Table I), optional size -M/-L/-S, or tshirt
    fabric: 'A'
    # obstacle: none, case1..case4, fig10 or "XMIN,XMAX,ZMAX" [m]
    obstacle: 'none'
    # seed of the hard-to-estimate factors (airflow, fabric variation, camera noise)
    seed: 0
    # scale of the hard-to-estimate factors (1 calibrated, 0 none)
    variation: 1.0
    # fabric face: across (perpendicular to the x travel, the default) or along (in the x-z plane)
    orientation: 'across'
    # cloth model: v2 (added mass, converged; the shipped 2D models' twin) or v1 (the earlier
    # twin, the 3D model's); '': the default (v2)
    physics: ''
    # camera image size [px] (the sensor's full resolution is 1120 x 800)
    camera_width: 280
    camera_height: 200
    # endpoint state rate and physics command rate [Hz]
    endpoint_rate: 125.0
    # simulated seconds per wall second
    real_time_factor: 1.0
    # publish /clock and stamp messages with the simulation time
    publish_clock: false
    # what moves the endpoint: trajectory (/planner/trajectory) or fake_rc8 (b-CAP, in-process)
    endpoint_source: 'trajectory'
    # PlannedTrajectory to execute (latched)
    trajectory_topic: planner/trajectory
    # largest distance of a trajectory's start from the endpoint [m]
    start_tolerance: 0.005
    # address and b-CAP port of the in-process fake RC8 (endpoint_source fake_rc8)
    fake_rc8_host: '127.0.0.1'
    fake_rc8_port: 5007
    # control cycles without a pose the fake RC8 tolerates while moving (0: a strict RC8)
    fake_rc8_max_empty_cycles: 2
    # longest wall time a tick waits for the bridge's next pose in synchronous slave mode, so
    # that the simulated controller cycles in lockstep with the bridge [s] (0: no wait)
    fake_rc8_lockstep_timeout: 0.0
    # publish the /sim/ ground-truth topics
    publish_truth: true
    # publish /robot/endpoint (false when denso_bridge publishes it from the fake RC8's replies,
    # so that the topic has exactly one source)
    publish_endpoint: true
    # A gust the plan does not know (issue 15): air along gust_direction (base_link) rising
    # to gust_speed [m/s] (0: none) over gust_rise [s], from gust_time [s] after the
    # endpoint first moves.
    gust_speed: 0.0
    gust_time: 0.2
    gust_rise: 0.2
    gust_direction: [-1.0, 0.0, 0.0]
