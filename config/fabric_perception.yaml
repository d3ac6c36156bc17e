# fabric_perception: camera cloud -> fabric OBB (paper III-A).
# Every parameter is declared, with its description and unit, by the node (see
# obb_fabric_perception/parameter_specs.py); docs/perception.md explains the choices.
# Not set here, so that they follow obb_fabric/cell_geometry.py (the twin and the
# planner read the same numbers); set them here for a real cell:
#   camera_position, camera_quaternion, attach_offset, clamp_offset, clamp_size
fabric_perception:
  ros__parameters:
    # --- camera
    # fallback: the frame_id whose pose in base_link the camera_position and camera_quaternion give, used when TF does not relate it to base_link (clouds in any frame TF relates to base_link are accepted)
    camera_frame: 'camera'
    # shortest interval between two warnings of the same kind [s]
    warn_period: 5.0
    # largest cloud processed; a larger one is dropped with a log line [bytes] (32 MiB)
    max_cloud_bytes: 33554432
    # --- node
    # how long endpoint states are kept to match clouds [s]
    endpoint_horizon: 2.0
    # largest gap between a capture stamp and the nearest endpoint state when the stamp is not bracketed by two states [s]
    endpoint_tolerance: 0.1
    # longest a cloud waits for an endpoint state at or after its capture stamp, to interpolate rather than extrapolate (0: never) [s]
    endpoint_wait: 1.0
    # clouds held while waiting for endpoint states; when full, the oldest is processed at once
    max_waiting_clouds: 4
    # cut the boxes latched on /obstacles out of the fabric region
    use_obstacles: true
    # publish no OBB before /obstacles has been received (an obstacle beside the fabric would otherwise join it)
    wait_for_obstacles: false
    # publish the extracted fabric points on /fabric/points
    publish_points: true
    # --- pipeline
    # voxel grid leaf size (paper III-A step 1) [m]
    voxel_size: 0.005
    # radius outlier removal: neighbourhood radius [m]
    outlier_radius: 0.018
    # radius outlier removal: fewest other points within the radius
    outlier_min_neighbors: 6
    # fabric width along the clamped edge [m]
    fabric_width: 0.28
    # fabric height, clamped part included [m]
    fabric_height: 0.415
    # largest swing of the fabric from vertical, bounds the extraction region [rad]
    max_swing: 1.308996939
    # margin of the extraction region beyond the fabric envelope [m]
    region_margin: 0.03
    # margin removed around the clamp tool box [m]
    clamp_margin: 0.003
    # margin removed around each detected obstacle box [m]
    obstacle_margin: 0.004
    # keep the points connected to the clamp through cells of this size (0: off) [m]
    connect_distance: 0.02
    # the seed of that connection: points this far below the clamp lip [m]
    attach_band: 0.04
    # fewest fabric points for an OBB at all
    min_points: 30
    # fewer fabric points than this: the OBB is partial
    partial_min_points: 400
    # longest OBB extent below this fraction of the fabric height: partial [1]
    partial_length_fraction: 0.7
    # second OBB extent below this fraction of the fabric width: partial [1]
    partial_width_fraction: 0.8
    # an OBB corner projecting closer than this to the image border: partial [px]
    border_margin_px: 2.0
    # near end of the camera working range along its optical axis [m]
    min_range: 0.5
    # far end of the camera working range along its optical axis [m]
    max_range: 1.45
    # fabric points this close to either end of the working range: partial [m]
    range_margin: 0.01
