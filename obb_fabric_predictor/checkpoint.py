"""Checkpoints of the learned predictors: save, load, and wrap as a rollout `Predictor`.

A checkpoint is a `torch.save` dict: `format` (CHECKPOINT_FORMAT), `model_config` and
`train_config` (dicts of obb_fabric_predictor.config), `state_dict` (weights stored in
`weights_dtype`, fp16 by default so the paper-size Transformer fits in git at ~30 MB; the
normalisation buffers stay fp32), and `meta` (data, metrics, command: free-form).
"""

import copy
import pathlib
from dataclasses import asdict

import numpy as np
import torch

from obb_fabric_predictor.config import PRECISIONS, ModelConfig, TrainConfig, from_dict
from obb_fabric_predictor.model import OBBTransformer, bfloat16_matrices, build_model
from obb_fabric_predictor.packed_transformer import PackedTransformer
from obb_fabric_predictor.rollout import WindowedPredictor

CHECKPOINT_FORMAT = 'obb_fabric_predictor/1'
_DTYPES = {'float16': torch.float16, 'bfloat16': torch.bfloat16, 'float32': torch.float32}


def save_checkpoint(path, model, train_config: TrainConfig | None = None, meta: dict | None = None,
                    weights_dtype: str = 'float16') -> pathlib.Path:
    """Write `model` (OBBTransformer or OBBLSTM) to `path`; returns the path."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    dtype = _DTYPES[weights_dtype]
    params = {name for name, _ in model.named_parameters()}
    state = {k: (v.detach().to('cpu', dtype) if k in params else v.detach().cpu())
             for k, v in model.state_dict().items()}
    torch.save({
        'format': CHECKPOINT_FORMAT,
        'model_config': asdict(model.cfg),
        'train_config': asdict(train_config or TrainConfig()),
        'weights_dtype': weights_dtype,
        'state_dict': state,
        'meta': meta or {},
    }, path)
    return path


def load_checkpoint(path, device: str = 'cpu'):
    """Return (model in eval mode, float32, on `device`; the checkpoint dict).

    Raises FileNotFoundError for a missing file and ValueError naming the problem for a file
    that is not a checkpoint of this format or does not match its own configuration.
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(f'predictor checkpoint not found: {path}')
    try:
        ckpt = torch.load(path, map_location='cpu', weights_only=True)
    except Exception as exc:  # torch raises many types for a file that is not a checkpoint
        raise ValueError(f'{path} is not a readable torch checkpoint: {exc}') from exc
    if not isinstance(ckpt, dict) or ckpt.get('format') != CHECKPOINT_FORMAT:
        found = ckpt.get('format') if isinstance(ckpt, dict) else type(ckpt).__name__
        raise ValueError(f'{path} is not an {CHECKPOINT_FORMAT} checkpoint (format: {found!r})')
    try:
        model = build_model(from_dict(ModelConfig, ckpt['model_config']))
        model.load_state_dict({k: v.float() for k, v in ckpt['state_dict'].items()})
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise ValueError(f'{path} does not match its model configuration: {exc}') from exc
    return model.to(device).eval(), ckpt


def resolve_device(device: str) -> str:
    """Map 'auto' to 'cuda' when available, else 'cpu'; pass others through."""
    if device == 'auto':
        return 'cuda' if torch.cuda.is_available() else 'cpu'
    return device


class LearnedPredictor(WindowedPredictor):
    """A trained model as a batched rollout `Predictor` (numpy in, numpy out).

    precision: 'float32', or 'bfloat16' = the matrix products in bfloat16 (several times faster
    on CPUs with AMX); layer norms, the residual stream and the boxes stay float32. Casting the
    whole network to bfloat16 moved the paper-size Transformer's boxes by 24 mm; this moves
    them by under 2 mm (docs/results.md). On the CPU a Transformer's layers run as a
    PackedTransformer (its weight matrices packed once for oneDNN, in `precision`); otherwise a
    copy with bfloat16 weight matrices (model.bfloat16_matrices) runs under torch's autocast.
    """

    def __init__(self, model, device: str = 'cpu', precision: str = 'float32'):
        if precision not in PRECISIONS:
            raise ValueError(f'precision must be one of {PRECISIONS}, got {precision!r}')
        model = copy.deepcopy(model)
        packed = isinstance(model, OBBTransformer) and torch.device(device).type == 'cpu'
        if packed:  # its own precision; the small input and output layers stay float32
            model.transformer = PackedTransformer(model.transformer, _DTYPES[precision])
        elif precision == 'bfloat16':
            model = bfloat16_matrices(model)
        self.autocast = precision == 'bfloat16' and not packed
        self.model = model
        self.device = device
        super().__init__(self._step, window=model.cfg.window)

    @torch.inference_mode()
    def _step(self, past_s, past_pv, next_pv) -> np.ndarray:
        tensors = [torch.as_tensor(np.array(a, dtype=np.float32), device=self.device)
                   for a in (past_s, past_pv, next_pv)]
        with torch.autocast(torch.device(self.device).type, dtype=torch.bfloat16,
                            enabled=self.autocast):
            return self.model(*tensors).double().cpu().numpy()


def load_learned_predictor(path, device: str = 'cpu',
                           precision: str = 'float32') -> LearnedPredictor:
    """Load a checkpoint as a rollout predictor (see load_checkpoint for the errors)."""
    device = resolve_device(device)
    model, _ = load_checkpoint(path, device)
    return LearnedPredictor(model, device, precision)
