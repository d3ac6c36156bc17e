# Issue 15, session 5: an obstacle seen late. Beside the surveyed box s1 under the start, a
# second box x -120..-20 mm, top -1320 mm, before the goal, is in the cell but not in the
# survey; the obstacle detector reports it 0.3 s into the motion (the fabric meets it in the
# back-swing onto the goal, which the truth-trained model now predicts). The same seeds open
# loop and with the motion monitor. Fresh seeds 8801-8810.
cases: ['0.1500,0.3600,-1.2800']
fabric: A
late_obstacles: ['-0.1200,-0.0200,-1.3200']
late_obstacle_time: 0.3
trials: 10
seed: 8800
margins: [calibrated]
monitor: true
