# A held-out check of the placements table (issue 13): 6 scenes drawn at random, never tuned on
# (numpy default_rng(13013): obstacle centre x uniform in -170..300 mm, width 100-200 mm, top
# -1365..-1325 mm; 4 single and 2 pairs; draws touching the fabric at rest or overlapping each
# other skipped), 10 executions each, at the cell's margin.
cases:
  - '0.206,0.392,-1.3253'
  - '0.155,0.271,-1.3645'
  - '-0.155,-0.03,-1.3255'
  - '-0.047,0.128,-1.3634'
  - ['0.112,0.212,-1.364', '-0.124,0.021,-1.3566']
  - ['-0.13,-0.015,-1.3373', '0.224,0.347,-1.356']
fabric: A
predictor: models/obb_transformer.pt
trials: 10
seed: 9000
# The model's calibrated margin (as placements.yaml; the earlier runs: 0.0179).
margins: [calibrated]
search: scene
on_no_safe_candidate: naive
