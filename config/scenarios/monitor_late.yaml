# Issue 15, an obstacle seen late: a second box beyond the first, x -120..-20 mm with its top at
# -1360 mm, is in the cell but not in the survey the plan was made from; the obstacle detector
# reports it 0.3 s after the motion starts. The same seeds open loop and with the motion
# monitor. 4 scenes x 5.
cases: [case2, case3, case4, fig10]
fabric: A
late_obstacles: ['-0.1200,-0.0200,-1.3600']
late_obstacle_time: 0.3
trials: 5
seed: 7300
margins: [calibrated]
monitor: true
