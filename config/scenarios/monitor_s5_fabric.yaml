# Issue 15, session 5: a fabric that differs from the planned one (the cell observed and
# planned A, the operator loaded B: 3.2 times heavier, it swings up less), the truth-trained
# Transformer at its calibrated margin, twin 'v2'; s1 under the start and x1 mid-path. The
# same seeds open loop and with the motion monitor. Fresh seeds 8701-8710.
cases: ['0.1500,0.3600,-1.2800', '0.0000,0.1000,-1.2700']
fabric: A
executed_fabric: B
trials: 10
seed: 8700
margins: [calibrated]
monitor: true
