# Obstacle placements across the whole path at the cell's margin (issue 13): mid-path, near the
# goal, two obstacles, and Table III's obstacles with tops 15-25 mm higher. A case is
# 'XMIN,XMAX,ZMAX' [m] or a list of them (several obstacles in one scene). The planner searches
# the scene's box (search: scene) and falls back to the naive path when no candidate is
# predicted safe; 12 scenes x 20 executions.
cases:
  - '-0.05,0.10,-1.35'                         # mid-path, 150 mm wide
  - '-0.08,0.02,-1.34'                         # mid-path, narrow (100 mm)
  - '-0.13,0.07,-1.36'                         # mid-path, wide (200 mm), low
  - '0.0,0.2,-1.325'                           # mid-path, top 25 mm above Table III's
  - '-0.13,-0.05,-1.345'                       # near the goal
  - '-0.15,-0.06,-1.355'                       # near the goal, closer
  - ['0.18,0.30,-1.345', '-0.10,0.0,-1.335']   # two: near the start and mid-path
  - ['0.0,0.1,-1.35', '-0.14,-0.08,-1.34']     # two: mid-path and near the goal
  - '0.1746,0.3821,-1.3283'                    # case 1, top 20 mm higher
  - '0.1487,0.3580,-1.3279'                    # case 2, top 20 mm higher
  - '0.1981,0.2989,-1.3330'                    # case 3, top 15 mm higher
  - '0.1566,0.2562,-1.3235'                    # case 4, top 25 mm higher
fabric: A
predictor: models/obb_transformer.pt
trials: 20
seed: 7000
# The model's calibrated margin (models/obb_transformer.calibration.json, issue 14; without a
# file fitted for the shipped checkpoint, the configured 15.6 mm with a warning). The 'v1' and
# first 'v2' tables in docs/results.md ran at 0.0179, margin_200.yaml's 2-sigma.
margins: [calibrated]
search: scene
on_no_safe_candidate: naive
