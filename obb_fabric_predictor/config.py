"""Configuration of the learned predictors and of their training, as dataclasses.

Defaults are the paper's (V-B) where it gives a value; the rest are this project's choices,
named as such. A checkpoint stores its `ModelConfig` and `TrainConfig` as dicts.
"""

from dataclasses import dataclass, fields

#: Model kinds `obb-fabric train --model` accepts.
MODEL_KINDS = ('transformer', 'lstm')
#: How the candidate trajectory's future endpoint motion enters the decoder (the paper is
#: silent; docs/predictor.md): 'future' = decoder token k is (p, v) at t+k concatenated with a
#: box state; 'none' = the decoder sees only the observed past (the ablation).
CONDITIONINGS = ('future', 'none')
#: Node parameters of how a learned model runs, shared by every node that loads one
#: (name: (default, description)).
RUNTIME_PARAMETERS = {
    'device': ('cpu', "torch device of a learned model: 'cpu', 'cuda' or 'auto'"),
    'threads': (2, 'torch CPU threads of a learned model [count]'),
    'precision': ('float32', "matrix products of a learned model: 'float32' or 'bfloat16' "
                             '(several times faster on CPUs with AMX)'),
}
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


@dataclass
class ModelConfig:
    """Architecture of OBB-Transformer or OBB-LSTM (paper III-B, V-B)."""

    kind: str = 'transformer'
    #: Observed and predicted steps per window L (paper: 5).
    window: int = 5
    conditioning: str = 'future'
    # OBB-Transformer (paper: 8 heads, hidden 512, 2 + 2 layers, FF 2048, dropout 0.1).
    d_model: int = 512
    n_heads: int = 8
    n_encoder_layers: int = 2
    n_decoder_layers: int = 2
    d_feedforward: int = 2048
    dropout: float = 0.1
    #: Layer norm before each sub-layer (pre-LN) instead of after it (post-LN, PyTorch's and
    #: the original Transformer's default): pre-LN trains stably at a higher learning rate
    #: without a long warm-up, which matters in a CPU budget of a few thousand steps.
    norm_first: bool = False
    #: Coordinates of the positions the model sees: 'base_link' (the paper) or 'endpoint' =
    #: box centers and endpoint positions relative to the last observed endpoint position,
    #: which makes the prediction invariant to where in the cell the window lies.
    frame: str = 'base_link'
    #: Transformer output: False = S directly (the paper); True = a learned change added to
    #: the last box carried rigidly with the endpoint (the rigid baseline's prediction).
    residual: bool = False
    #: Unit of that change: 'state' = the standard deviation of each box feature, 'delta' =
    #: that of its change from one frame to the next (finer for the features that barely move
    #: in a window: thickness, width, angle).
    residual_unit: str = 'state'
    # OBB-LSTM (paper: hidden 8192, predicting the change of S per step).
    lstm_hidden: int = 8192

    def __post_init__(self):
        """Reject unknown kinds and conditionings early, naming the choices."""
        if self.kind not in MODEL_KINDS:
            raise ValueError(f'model kind must be one of {MODEL_KINDS}, got {self.kind!r}')
        if self.residual_unit not in RESIDUAL_UNITS:
            raise ValueError(f'residual_unit must be one of {RESIDUAL_UNITS}, '
                             f'got {self.residual_unit!r}')
        if self.frame not in FRAMES:
            raise ValueError(f'frame must be one of {FRAMES}, got {self.frame!r}')
        if self.conditioning not in CONDITIONINGS:
            raise ValueError(f'conditioning must be one of {CONDITIONINGS}, '
                             f'got {self.conditioning!r}')


@dataclass
class TrainConfig:
    """Optimisation (paper: Adam, MSE, batch 512, at most 2000 epochs with early stopping)."""

    batch_size: int = 512
    max_epochs: int = 2000
    #: Adam learning rate (not in the paper; this project's choice).
    learning_rate: float = 3e-4
    #: Steps of linear learning-rate warm-up from 0 (not in the paper; 0: none).
    warmup_steps: int = 0
    #: After the warm-up: 'constant', or 'cosine' decay to 0 at max_epochs (not in the paper).
    lr_schedule: str = 'constant'
    #: Largest gradient norm per step (not in the paper; 0: no clipping).
    grad_clip: float = 0.0
    #: Standard deviation of Gaussian noise added to the observed boxes of each training
    #: sample, in units of the model's box standard deviation (not in the paper; 0: none): a
    #: rollout feeds the model its own imperfect predictions, noise teaches it to expect them.
    input_noise: float = 0.0
    #: 'state': the MSE of the standardised box states (the paper's MSE); 'corners': the MSE of
    #: the box's x-z corners and y extent in cm (not in the paper), which weighs center, size
    #: and angle errors by how far they move the box's outline, as IoU and clearance see it.
    loss: str = 'state'
    #: Stop after this many epochs without a better validation loss (not in the paper).
    patience: int = 30
    #: Stop after this much wall time [s] (0: no limit), to fit a CPU budget.
    max_seconds: float = 0.0
    #: Windows predicted in a row per training sample, each on the previous predictions (1 =
    #: the paper's one-window training; more trains the rollout the planner runs).
    rollout_windows: int = 1
    seed: int = 0
    #: CPU threads torch may use (the machine has 2 cores).
    num_threads: int = 2

    def __post_init__(self):
        """Reject an unknown learning-rate schedule or loss early."""
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f'lr_schedule must be one of {LR_SCHEDULES}, '
                             f'got {self.lr_schedule!r}')
        if self.loss not in LOSSES:
            raise ValueError(f'loss must be one of {LOSSES}, got {self.loss!r}')


def from_dict(cls, values: dict):
    """Build dataclass `cls` from a dict, ignoring keys it does not have (older checkpoints)."""
    names = {f.name for f in fields(cls)}
    return cls(**{k: v for k, v in values.items() if k in names})

