# Parameters of the fabric_predictor node (obb_fabric_predictor/fabric_predictor_node.py).
fabric_predictor:
  ros__parameters:
    # Predictor: a checkpoint path, 'rigid' or 'physics'; empty = models/obb_transformer.pt.
    model: ''
    # torch device: cpu, cuda or auto.
    device: cpu
    # torch CPU threads [count].
    threads: 2
    # layers of a learned model: float32 or bfloat16 (several times faster with AMX).
    precision: float32
    obb_topic: fabric/obb
    endpoint_topic: robot/endpoint
    predicted_topic: fabric/predicted
    service_name: predict_fabric_motion
    # Time span of the rolling /fabric/predicted series [s] (13 boxes at 13 Hz).
    horizon: 1.0
    # Largest gap between consecutive observed boxes within one sequence [s] (1.5 frames).
    max_gap: 0.12
