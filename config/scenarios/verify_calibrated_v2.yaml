# Held-out verification of the calibrated margin on twin 'v2' (issue 14, session 4): 24 scenes
# drawn like `obb-fabric calibrate collect`'s random boxes (obb_fabric_app.calibration.draw_scene,
# seeds 200000-200030, the coverage placements left out: fresh, in no calibration or earlier
# verification), fabric A, twin 'v2', observed with seed 95000, executed with seeds 95001..
# Margins: 0, the paper's 2-sigma rule on the same scenes ('auto'), the calibrated one; 24 x 42 = 1,008
# executions per margin in the full run:
#   obb-fabric trials --scenario config/scenarios/verify_calibrated_v2.yaml --json out/verify_v2.json
cases:
  - '0.1855,0.3204,-1.3742'
  - '-0.0767,0.0389,-1.3604'
  - ['-0.1299,-0.0431,-1.3500', '0.0329,0.2114,-1.3547']
  - '0.0060,0.0674,-1.3634'
  - '-0.0377,0.1682,-1.3417'
  - '0.1433,0.2871,-1.3748'
  - ['-0.0145,0.1350,-1.3531', '0.2767,0.4681,-1.3585']
  - '0.0223,0.1629,-1.3655'
  - '0.1333,0.1934,-1.3644'
  - '-0.0135,0.1122,-1.3590'
  - '-0.0846,0.0662,-1.3428'
  - '0.2429,0.3043,-1.3502'
  - ['0.0376,0.0988,-1.3459', '0.2189,0.4338,-1.3499']
  - '0.0705,0.1516,-1.3728'
  - '0.1972,0.3883,-1.3595'
  - '-0.0813,0.1022,-1.3568'
  - '0.0767,0.2144,-1.3704'
  - ['-0.1505,-0.0116,-1.3584', '0.2352,0.4402,-1.3439']
  - '-0.0127,0.1242,-1.3559'
  - '-0.0146,0.0969,-1.3584'
  - ['0.1201,0.2974,-1.3451', '-0.0743,-0.0101,-1.3624']
  - ['0.0287,0.1005,-1.3453', '0.2575,0.3833,-1.3499']
  - '0.2660,0.3652,-1.3475'
  - '0.0638,0.2401,-1.3455'
fabric: A
predictor: models/obb_transformer.pt
trials: 42
seed: 95000
margins: [0.0, auto, calibrated]
search: scene
on_no_safe_candidate: naive
physics: v2
