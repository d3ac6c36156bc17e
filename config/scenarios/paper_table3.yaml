# The paper's collision-avoidance protocol (V-C3) on Table III's four obstacle cases and the
# obstacle of Fig. 10, fabric A: plan with d*_min = 0, execute each plan `trials` times in the
# twin, then plan again with d*_min = 2 x the largest std of the observed d_min ('auto').
cases: [case1, case2, case3, case4, fig10]
fabric: A
predictor: models/obb_transformer.pt
trials: 20
seed: 1000
margins: [0.0, auto]
