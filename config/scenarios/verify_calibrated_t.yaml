# Held-out verification of the truth-trained Transformer's calibrated margin (issue 14, session 5):
# 36 scenes drawn like `obb-fabric calibrate collect`'s random boxes (obb_fabric_app.calibration.draw_scene,
# seeds 140000-140044, the coverage placements left out: fresh, in no calibration or earlier
# verification), fabric A, twin 'v2', observed with seed 141000, executed with seeds 141001..141040.
# Up to 36 x 40 = 1,440 executions at the calibrated margin (a scene the planner sends nothing in
# has none), in parts:
#   obb-fabric trials --scenario config/scenarios/verify_calibrated_t.yaml --cases 0:6 --workers 1 --json out/verify_t_0_6.json
cases:
- 0.0797,0.1467,-1.3456
- -0.1126,-0.0317,-1.3569
- 0.2784,0.3752,-1.3675
- 0.0383,0.2379,-1.3431
- 0.1426,0.3002,-1.3598
- -0.0181,0.0974,-1.3584
- 0.0051,0.0820,-1.3551
- -0.0378,0.1780,-1.3686
- 0.1183,0.2401,-1.3484
- 0.1082,0.2929,-1.3683
- ['0.2119,0.3033,-1.3506', '-0.0960,0.1240,-1.3472']
- 0.2220,0.4053,-1.3460
- 0.2003,0.4143,-1.3647
- 0.2742,0.3834,-1.3432
- 0.0427,0.2560,-1.3602
- -0.0949,0.0333,-1.3405
- -0.0216,0.1717,-1.3484
- 0.2722,0.3944,-1.3492
- 0.0965,0.1966,-1.3554
- -0.0474,0.1329,-1.3446
- 0.1548,0.2956,-1.3666
- -0.1225,0.0426,-1.3593
- 0.0276,0.0951,-1.3525
- -0.0510,0.0934,-1.3426
- ['0.2142,0.4336,-1.3476', '-0.0470,0.0371,-1.3433']
- -0.1217,-0.0609,-1.3543
- 0.1246,0.2033,-1.3618
- -0.0158,0.0956,-1.3748
- -0.1398,0.0275,-1.3623
- 0.1686,0.3264,-1.3693
- 0.0347,0.2464,-1.3403
- -0.0499,0.1661,-1.3441
- -0.1426,-0.0039,-1.3707
- 0.0381,0.2234,-1.3515
- 0.2187,0.2918,-1.3400
- ['-0.0080,0.1890,-1.3743', '0.2683,0.3597,-1.3566']
fabric: A
predictor: models/obb_transformer.pt
trials: 40
seed: 141000
margins: [calibrated]
search: scene
on_no_safe_candidate: naive
physics: v2
