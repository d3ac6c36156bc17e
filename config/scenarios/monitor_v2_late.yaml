# Issue 15 on twin 'v2', an obstacle seen late: beside the surveyed box under the start, a
# second box x -120..-20 mm with its top at -1320 mm is in the cell but not in the survey the
# plan was made from; the obstacle detector reports it 0.3 s after the motion starts
# ('v2''s fabric A clears monitor_late.yaml's -1360 mm top by 31.5 mm). The same seeds open
# loop and with the motion monitor. Seeds 8301-8308, not used while the monitor was designed.
cases: ['0.1500,0.3600,-1.2800']
fabric: A
late_obstacles: ['-0.1200,-0.0200,-1.3200']
late_obstacle_time: 0.3
trials: 8
seed: 8300
margins: [calibrated]
monitor: true
