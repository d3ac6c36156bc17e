# Fresh held-out placements (issue 13, session 4): 6 scenes drawn at random in session 4 and
# never planned or tuned on before their run (numpy default_rng(13413), out of the same
# distribution as placements_heldout.yaml: obstacle centre x uniform in -170..300 mm, width
# 100-200 mm, top -1365..-1325 mm; 4 single and 2 pairs; draws touching the nominal fabric at
# rest or overlapping each other redrawn), 10 executions each, at the cell's margin.
cases:
  - '-0.077,0.115,-1.353'
  - '-0.091,0.063,-1.3554'
  - '-0.165,-0.021,-1.3592'
  - '-0.114,-0.003,-1.3273'
  - ['0.162,0.338,-1.3323', '-0.144,-0.03,-1.3593']
  - ['-0.148,0.038,-1.3297', '0.179,0.281,-1.3299']
fabric: A
predictor: models/obb_transformer.pt
trials: 10
seed: 9500
# The model's calibrated margin (as placements.yaml; the earlier runs: 0.0179).
margins: [calibrated]
search: scene
on_no_safe_candidate: naive
