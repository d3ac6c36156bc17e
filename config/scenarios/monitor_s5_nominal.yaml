# Issue 15, session 5: nominal executions with and without the motion monitor, the
# truth-trained Transformer (3620558a) at its calibrated margin, twin 'v2'. No disturbance, so
# every stop where the open-loop execution of the same seed is clear is a false stop. Scenes
# near the margin: s1 under the start, x1 mid-path (its straight path predicted 24.6 mm at
# 15.6 mm), s2 lower and wider than s1, case2 (x2 '-0.0500,0.0500,-1.2900' was dropped: at
# the calibrated 60 mm the planner sends nothing there). Fresh seeds 8501-8525, not used
# while the monitor or these scenes were shaped (design seed 1001, survey seed 1000).
cases: ['0.1500,0.3600,-1.2800', '0.0000,0.1000,-1.2700', '0.1000,0.3600,-1.2850', case2]
fabric: A
trials: 25
seed: 8500
margins: [calibrated]
monitor: true
