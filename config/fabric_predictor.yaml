# Parameters of the fabric_predictor node (obb_fabric_predictor/fabric_predictor_node.py).
fabric_predictor:
  ros__parameters:
    # Predictor: a checkpoint path, 'rigid' or 'physics'; empty = models/obb_transformer.pt.
    model: ''
    # torch device: cpu, cuda or auto.
    device: cpu
    # torch CPU threads [count], in the node's own thread (one prediction gains nothing from two).
    threads: 1
    # layers of a learned model in the service: float32 or bfloat16 (several times faster with AMX).
    precision: float32
    # layers of the rolling /fabric/predicted series (0.5 mm from float32 over 1 s; use float32
    # on a CPU without AMX or AVX512-BF16).
    rolling_precision: bfloat16
    # A box that waited longer than this in the queue is buffered, not rolled out [s] (1 frame).
    max_box_wait: 0.07692307692307693
    obb_topic: fabric/obb
    endpoint_topic: robot/endpoint
    predicted_topic: fabric/predicted
    service_name: predict_fabric_motion
    # Time span of the rolling /fabric/predicted series [s] (13 boxes at 13 Hz).
    horizon: 1.0
    # Largest gap between consecutive observed boxes within one sequence [s] (1.5 frames).
    max_gap: 0.12
