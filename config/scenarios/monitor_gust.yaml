# Issue 15, a draught stronger than the calibration saw: air along -x (with the motion, so the
# fabric feels less wind and swings up less) rising to 0.6 m/s from 0.2 s after the motion
# starts, over 0.2 s (the calibrated airflow is 0.065 m/s). The same seeds open loop and with
# the motion monitor. 4 scenes x 5.
cases: [case2, case3, case4, fig10]
fabric: A
gust: {speed: 0.6, time: 0.2, rise: 0.2, direction: [-1.0, 0.0, 0.0]}
trials: 5
seed: 7200
margins: [calibrated]
monitor: true
