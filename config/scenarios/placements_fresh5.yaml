# Fresh held-out placements (issue 13, session 5): 8 scenes drawn at random in session 5 and
# never planned or tuned on before their run (numpy default_rng(51305), a seed not used before,
# out of the same distribution as placements_heldout.yaml and placements_fresh.yaml: obstacle
# centre x uniform in -170..300 mm, width 100-200 mm, top -1365..-1325 mm; 5 single and 3
# pairs; draws the scene check refuses or overlapping each other redrawn), 8 executions each,
# at the model's calibrated margin.
cases:
  - '0.18,0.319,-1.3488'
  - '-0.097,0.072,-1.3443'
  - '0.076,0.216,-1.3512'
  - '0.103,0.272,-1.3574'
  - '-0.109,0.086,-1.3272'
  - ['0.133,0.289,-1.3316', '-0.164,0.029,-1.3568']
  - ['0.068,0.187,-1.3637', '-0.158,-0.047,-1.3569']
  - ['-0.16,-0.024,-1.3622', '0.085,0.21,-1.3559']
fabric: A
predictor: models/obb_transformer.pt
trials: 8
seed: 9600
margins: [calibrated]
search: scene
on_no_safe_candidate: naive
