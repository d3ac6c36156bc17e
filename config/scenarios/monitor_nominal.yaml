# Issue 15, nominal executions with and without the motion monitor (obb-fabric trials): the
# same seeds executed open loop and with the monitor in the loop; no disturbance, so every
# intervention is one that was not needed and every stop is a false stop. 5 scenes x 20.
cases: [case2, case3, case4, fig10, '0.1600,0.3600,-1.3600']
fabric: A
trials: 20
seed: 7000
margins: [calibrated]
monitor: true
