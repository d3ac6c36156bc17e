# Issue 15, session 5: a draught stronger than the calibration saw, air along -x (with the
# motion) rising to 1.0 m/s from 0.2 s after the motion starts, over 0.2 s; the truth-trained
# Transformer at its calibrated margin, twin 'v2'. x1 mid-path (on design seed 1001 at 15.6 mm
# open loop -0.6 mm, the monitor's lift 2.7 mm) and s1 under the start. The same seeds open
# loop and with the motion monitor. Fresh seeds 8601-8610.
cases: ['0.0000,0.1000,-1.2700', '0.1500,0.3600,-1.2800']
fabric: A
gust: {speed: 1.0, time: 0.2, rise: 0.2, direction: [-1.0, 0.0, 0.0]}
trials: 10
seed: 8600
margins: [calibrated]
monitor: true
