"""Configuration of the learned predictors and of their training, as dataclasses.

Defaults are the paper's (V-B) where it gives a value; the rest are this project's choices,
named as such. A checkpoint stores its `ModelConfig` and `TrainConfig` as dicts.
"""

from dataclasses import dataclass, fields

from obb_fabric.parameters import Settings, param

#: Model kinds `obb-fabric train --model` accepts.
MODEL_KINDS = ('transformer', 'lstm')
#: How the candidate trajectory's future endpoint motion enters the decoder (the paper is
#: silent; docs/predictor.md): 'future' = decoder token k is (p, v) at t+k concatenated with a
#: box state; 'none' = the decoder sees only the observed past (the ablation).
CONDITIONINGS = ('future', 'none')
#: Precisions of a learned model's matrix products at inference (checkpoint.LearnedPredictor).
PRECISIONS = ('float32', 'bfloat16')
#: Learning-rate schedules after the warm-up (TrainConfig.lr_schedule).
LR_SCHEDULES = ('constant', 'cosine')
#: Training losses (TrainConfig.loss).
LOSSES = ('state', 'corners')
#: Units of the Transformer's residual output (ModelConfig.residual_unit).
RESIDUAL_UNITS = ('state', 'delta')
#: Position coordinates a model works in (ModelConfig.frame).
FRAMES = ('base_link', 'endpoint')


@dataclass(frozen=True)
class RuntimeParams(Settings):
    """How a learned model runs in a node: the parameters every node that loads one shares."""

    model: str = param('', "predictor: a checkpoint path, 'rigid' or 'physics'; empty = the "
                       'shipped models/obb_transformer.pt')
    device: str = param('cpu', 'torch device of a learned model', choices=('cpu', 'cuda', 'auto'))
    threads: int = param(2, 'torch CPU threads of a learned model', 'count', 1, 64)
    precision: str = param('float32', 'matrix products of a learned model (bfloat16: several '
                           'times faster on CPUs with AMX)', choices=PRECISIONS)


@dataclass
class ModelConfig(Settings):
    """Architecture of OBB-Transformer or OBB-LSTM (paper III-B, V-B)."""

    kind: str = param('transformer', 'model: OBB-Transformer or OBB-LSTM', choices=MODEL_KINDS,
                      flags=('--model',))
    window: int = param(5, 'observed and predicted steps per window L (paper: 5)', 'count',
                        1, 100)
    conditioning: str = param('future', 'how the future endpoint motion enters the decoder: '
                              "'future' = decoder token k is (p, v) at t+k with a box state, "
                              "'none' = only the observed past (the ablation)",
                              choices=CONDITIONINGS)
    # OBB-Transformer (paper: 8 heads, hidden 512, 2 + 2 layers, FF 2048, dropout 0.1).
    d_model: int = param(512, 'Transformer width (paper: 512)', 'count', 1)
    n_heads: int = param(8, 'Transformer attention heads (paper: 8)', 'count', 1)
    n_encoder_layers: int = param(2, 'Transformer encoder layers (paper: 2)', 'count', 1)
    n_decoder_layers: int = param(2, 'Transformer decoder layers (paper: 2)', 'count', 1)
    d_feedforward: int = param(2048, 'Transformer feed-forward width (paper: 2048)', 'count', 1)
    dropout: float = param(0.1, 'dropout (paper: 0.1)', '1', 0.0, 1.0)
    #: Pre-LN trains stably at a higher learning rate without a long warm-up, which matters in
    #: a CPU budget of a few thousand steps.
    norm_first: bool = param(False, 'Transformer with pre-LN sub-layers (layer norm first; '
                             "post-LN is PyTorch's and the original Transformer's default)")
    #: 'endpoint' makes the prediction invariant to where in the cell the window lies.
    frame: str = param('base_link', "positions the model sees: 'base_link' (the paper) or "
                       "'endpoint' (box centers and endpoint positions relative to the last "
                       'observed endpoint position)', choices=FRAMES)
    residual: bool = param(False, 'Transformer predicts a learned change added to the last box '
                           "carried rigidly with the endpoint (the rigid baseline's "
                           'prediction), not S directly (the paper)')
    #: 'delta' is finer for the features that barely move in a window (thickness, width, angle).
    residual_unit: str = param('state', "unit of that change: 'state' = each box feature's "
                               "standard deviation, 'delta' = that of its frame-to-frame change",
                               choices=RESIDUAL_UNITS)
    # OBB-LSTM (paper: hidden 8192, predicting the change of S per step).
    lstm_hidden: int = param(8192, 'OBB-LSTM hidden size (paper: 8192)', 'count', 1)


@dataclass
class TrainConfig(Settings):
    """Optimisation (paper: Adam, MSE, batch 512, at most 2000 epochs with early stopping)."""

    batch_size: int = param(512, 'windows per Adam step (paper: 512)', 'count', 1)
    max_epochs: int = param(2000, 'maximum epochs (paper: 2000)', 'count', 1,
                            flags=('--epochs',))
    learning_rate: float = param(3e-4, 'Adam learning rate (not in the paper)', '1', 0.0,
                                 flags=('--lr',))
    warmup_steps: int = param(0, 'steps of linear learning-rate warm-up from 0 (not in the '
                              'paper; 0: none)', 'count', 0)
    lr_schedule: str = param('constant', "after the warm-up: 'constant', or 'cosine' decay to 0 "
                             'at max_epochs (not in the paper)', choices=LR_SCHEDULES)
    grad_clip: float = param(0.0, 'largest gradient norm per step (not in the paper; 0: no '
                             'clipping)', '1', 0.0)
    #: A rollout feeds the model its own imperfect predictions; noise teaches it to expect them.
    input_noise: float = param(0.0, 'standard deviation of Gaussian noise added to the observed '
                               "boxes of each training sample, in units of the model's box "
                               'standard deviation (not in the paper; 0: none)', 'box std', 0.0)
    #: 'corners' weighs center, size and angle errors by how far they move the box's outline,
    #: as IoU and clearance see it.
    loss: str = param('state', "'state': the MSE of the standardised box states (the paper's "
                      "MSE); 'corners': the MSE of the box's x-z corners and y extent in cm (not "
                      'in the paper)', choices=LOSSES)
    patience: int = param(30, 'stop after this many epochs without a better validation loss '
                          '(not in the paper)', 'epochs', 1)
    max_seconds: float = param(0.0, 'stop after this much wall time, to fit a CPU budget '
                               '(0: no limit)', 's', 0.0)
    rollout_windows: int = param(1, 'windows predicted in a row per training sample, each on '
                                 "the previous predictions (1 = the paper's one-window "
                                 'training; more trains the rollout the planner runs)', 'count',
                                 1)
    seed: int = param(0, 'seed of the initialisation and the batch order')
    num_threads: int = param(2, 'CPU threads torch may use (the machine has 2 cores)', 'count',
                             1, flags=('--threads',))


@dataclass(frozen=True)
class PointLSTMConfig(Settings):
    """Architecture and training of PointLSTM (point_lstm.py; docs/predictor.md's recipe).

    `obb-fabric point-lstm train` has an option for each field.
    """

    points: int = param(48, 'points per frame, subsampled from the kept fabric points',
                        'count', 1)
    neighbours: int = param(6, 'nearest points of the previous frame each point gathers',
                            'count', 1)
    states: tuple = param((24, 48), 'state size of each of the two stacked cells', 'count')
    window: int = param(5, 'observed frames, and predicted frames per window L', 'count', 1)
    horizon_windows: int = param(2, 'predicted windows per training sample', 'count', 1)
    batch_size: int = param(32, 'training samples per Adam step', 'count', 1)
    learning_rate: float = param(2e-3, 'Adam learning rate', '', 0.0, flags=('--lr',))
    epochs: int = param(30, 'most training epochs', 'count', 1)
    seed: int = param(0, 'seed of the weights, the shuffle and the point draws', '', 0)


def from_dict(cls, values: dict):
    """Build dataclass `cls` from a dict, ignoring keys it does not have (older checkpoints)."""
    names = {f.name for f in fields(cls)}
    return cls(**{k: v for k, v in values.items() if k in names})

