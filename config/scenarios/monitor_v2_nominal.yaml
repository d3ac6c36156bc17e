# Issue 15 on twin 'v2', nominal executions with and without the motion monitor: no
# disturbance, so every stop where the open-loop execution of the same seed is clear is a false
# stop. The scenes whose plans sit near the margin (the paper's are easy on 'v2': their
# straight paths clear by 28-154 mm): s1 under the start, s2 lower and wider, m1 mid-path,
# plus case2. Seeds 8001-8020, not used while the monitor was designed.
cases: ['0.1500,0.3600,-1.2800', '0.1000,0.3600,-1.2850', '-0.0500,0.0500,-1.2300', case2]
fabric: A
trials: 20
seed: 8000
margins: [calibrated]
monitor: true
