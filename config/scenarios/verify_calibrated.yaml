# Verification of the calibrated margin (issue 14) on scenes NOT in the calibration set:
# 25 scenes drawn like `obb-fabric calibrate collect`'s random boxes
# (obb_fabric_app.calibration.draw_scene, seeds 100000-100029, the coverage work's placements left
# out), fabric A, observed with seed 90000, executed with seeds 90001.. (the calibration
# observes with its scene seeds 0..N and executes with seed * 100 + k). Margins: 0, the
# paper's 2-sigma rule on the same scenes ('auto'), the calibrated one. The full run,
# 25 scenes x 40 executions = 1,000 per margin:
#   obb-fabric trials --scenario config/scenarios/verify_calibrated.yaml --json out/verify.json
cases:
  - '-0.1569,-0.0725,-1.3577'
  - '0.0322,0.1598,-1.3696'
  - '0.0526,0.2196,-1.3624'
  - '0.0323,0.1239,-1.3492'
  - ['0.1047,0.2479,-1.3640', '-0.0856,0.0174,-1.3629']
  - '0.1884,0.2819,-1.3413'
  - '-0.0937,0.0377,-1.3576'
  - '0.0458,0.2121,-1.3616'
  - '0.1107,0.2559,-1.3469'
  - ['-0.1207,0.0930,-1.3521', '0.2194,0.2939,-1.3697']
  - '-0.0679,-0.0069,-1.3747'
  - ['0.2130,0.3441,-1.3528', '0.0200,0.0834,-1.3565']
  - '-0.0324,0.0457,-1.3515'
  - '0.2233,0.2883,-1.3496'
  - '-0.0088,0.0778,-1.3461'
  - ['0.2768,0.3505,-1.3588', '-0.0118,0.1832,-1.3669']
  - ['0.0257,0.1261,-1.3682', '0.2685,0.4044,-1.3541']
  - '-0.0264,0.1908,-1.3731'
  - '0.0446,0.2336,-1.3482'
  - '-0.0549,0.0697,-1.3719'
  - ['0.2747,0.4366,-1.3428', '0.0660,0.1616,-1.3469']
  - '0.1854,0.2722,-1.3629'
  - ['-0.1125,0.0665,-1.3645', '0.1342,0.2508,-1.3425']
  - '-0.0606,0.1164,-1.3721'
  - ['0.1329,0.3254,-1.3541', '-0.1558,0.0456,-1.3488']
fabric: A
predictor: models/obb_transformer.pt
trials: 40
seed: 90000
margins: [0.0, auto, calibrated]
search: scene
on_no_safe_candidate: naive
