# Issue 15 on twin 'v2', a draught stronger than the calibration saw: air along -x (with the
# motion: the fabric swings up less) rising to 0.6 m/s from 0.2 s after the motion starts,
# over 0.2 s. On 'v2' the paper's scenes clear it (case2: 46-51 mm), so the scenes of
# monitor_v2_fabric.yaml. The same seeds open loop and with the motion monitor. Seeds
# 8201-8205, not used while the monitor was designed (1001-1002 were).
cases: ['0.1500,0.3600,-1.2800', '-0.0500,0.0500,-1.2300']
fabric: A
gust: {speed: 0.6, time: 0.2, rise: 0.2, direction: [-1.0, 0.0, 0.0]}
trials: 5
seed: 8200
margins: [calibrated]
monitor: true
