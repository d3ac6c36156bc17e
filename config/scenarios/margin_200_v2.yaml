# issue 19: margin_200.yaml with the margin the protocol (paper_table3.yaml's 'auto') chose on twin
# v2 with the shipped truth-trained Transformer 3620558a: 2 x 6.9 mm = 13.8 mm (session 5; with
# a77fd04d, session 4: 13.9 mm)
# Over 200 executions with the margin the paper's protocol chose (obb-fabric trials with
# paper_table3.yaml: d*_min = 2 x the largest std of the observed d_min at d*_min = 0):
# Table III's obstacles and two more placements of obstacle A and B, 40 executions each.
cases: [case1, case2, case3, case4, fig10, '0.1600,0.3600,-1.3600', '0.2200,0.3200,-1.3550']
fabric: A
predictor: models/obb_transformer.pt
trials: 40
seed: 5000
margins: [0.013811]
