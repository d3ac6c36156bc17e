# obstacle_detector: camera cloud -> obstacle top surfaces (paper V-C3).
# Every parameter is declared, with its description and unit, by the node (see
# obb_fabric_perception/parameter_specs.py); docs/perception.md explains the choices.
# Not set here, so that they follow obb_fabric/cell_geometry.py (the twin and the
# planner read the same numbers); set them here for a real cell:
#   camera_position, camera_quaternion
obstacle_detector:
  ros__parameters:
    # --- camera
    # fallback: the frame_id whose pose in base_link the camera_position and camera_quaternion give, used when TF does not relate it to base_link (clouds in any frame TF relates to base_link are accepted)
    camera_frame: 'camera'
    # shortest interval between two warnings of the same kind [s]
    warn_period: 5.0
    # largest cloud processed; a larger one is dropped with a log line [bytes] (32 MiB)
    max_cloud_bytes: 33554432
    # --- node
    # frames whose detections are combined (median) into one result
    frames_to_average: 5
    # after a detection that found nothing, keep detecting on the next frames and publish as soon as an obstacle is found (its top may be hidden behind the fabric at first)
    retry_when_none: true
    # set true to detect again from the next frames (reset to false once the new result is published)
    redetect: false
    # --- detection
    # pass-through box lower corner in base_link [m]
    passthrough_min: [-0.8, 0.0, -2.2483]
    # pass-through box upper corner in base_link [m]
    passthrough_max: [1.0, 0.9, -1.1]
    # pixel stride over an organized cloud before RANSAC [px]
    pixel_stride: 1
    # voxel leaf size before RANSAC [m]
    voxel_size: 0.004
    # RANSAC inlier distance to the plane [m]
    plane_distance: 0.004
    # RANSAC iterations per plane
    ransac_iterations: 300
    # planes segmented per frame, one after the other
    max_planes: 8
    # a plane is a top surface when its normal is within this of z [rad]
    horizontal_tolerance: 0.0872664626
    # neighbour distance that connects a top-surface patch [m]
    cluster_distance: 0.015
    # fewest points of a top-surface patch
    min_points: 20
    # narrowest x and y width of a top-surface patch [m]
    min_width: 0.03
    # a side face widening a top must reach this far below it [m]
    side_min_drop: 0.2
    # a side face widening a top must lie within this of it in x and y [m]
    side_max_gap: 0.1
    # floor height, the bottom of each obstacle box, base_link [m]
    floor_z: -2.2983
    # RANSAC random seed (same frame, same answer)
    seed: 0
