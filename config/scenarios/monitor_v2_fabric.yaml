# Issue 15 on twin 'v2', a fabric that differs from the planned one: the cell observed and
# planned fabric A at rest, the operator loaded B (3.2 times heavier, stiffer): it swings up
# less than the plan assumed. On 'v2' the paper's scenes clear B too (case2: 45 mm), so the
# scenes are taller boxes: s1 under the start (the plan lifts to z -968 mm, predicted just
# above the margin), m1 mid-path. The same seeds open loop and with the motion monitor.
# Seeds 8101-8105, not used while the monitor was designed (1001-1002 were).
cases: ['0.1500,0.3600,-1.2800', '-0.0500,0.0500,-1.2300']
fabric: A
executed_fabric: B
trials: 5
seed: 8100
margins: [calibrated]
monitor: true
