# Issue 15, a fabric that differs from the planned one: the cell observed and planned fabric A
# at rest, the operator loaded B (3.2 times heavier, stiffer): it swings up less than the plan
# assumed. The same seeds open loop and with the motion monitor. 4 scenes x 5.
cases: [case2, case3, case4, fig10]
fabric: A
executed_fabric: B
trials: 5
seed: 7100
margins: [calibrated]
monitor: true
