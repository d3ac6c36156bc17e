"""OBB-Transformer, OBB-LSTM, baselines, dataset, training, metrics and the inference node."""
