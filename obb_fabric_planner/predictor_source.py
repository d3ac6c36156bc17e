"""Which fabric-motion predictor the planner uses in-process, by name or checkpoint path."""

import pathlib

from obb_fabric.paths import models_dir
from obb_fabric_predictor.cli import shipped_checkpoint
from obb_fabric_predictor.rollout import is_named_predictor


def resolve_model(spec: str = '') -> str:
    """Return the predictor spec for obb_fabric_predictor.rollout.load_predictor.

    '' means the shipped checkpoint when it exists, else 'rigid'; 'rigid', 'physics[:FABRIC]'
    and 'msd[:FILE]' name the baselines; a relative path that is not a file here is looked up
    in the models folder.
    """
    if not spec:
        shipped = shipped_checkpoint()
        return str(shipped) if shipped.is_file() else 'rigid'
    if is_named_predictor(spec):
        return spec
    path = pathlib.Path(spec).expanduser()
    if not path.is_file() and not path.is_absolute() and (models_dir() / path).is_file():
        return str(models_dir() / path)
    return str(path)


def load_model(spec: str = '', device: str = 'cpu', precision: str = 'float32'):
    """Load the predictor named by `spec` (see resolve_model); returns (predictor, spec used).

    device and precision apply to a learned model (obb_fabric_predictor.rollout.load_predictor).
    """
    from obb_fabric_predictor.rollout import load_predictor
    resolved = resolve_model(spec)
    return load_predictor(resolved, device=device, precision=precision), resolved
