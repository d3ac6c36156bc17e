"""The predictor registry: every fabric-motion predictor by name or checkpoint path.

Separate from the interface (rollout.py), which the implementations import: the registry
imports the implementations, each only when it is asked for (torch, the twin and Open3D are
heavy imports that a rigid baseline does not need).
"""

import pathlib
import sys

from obb_fabric.paths import models_dir
from obb_fabric_predictor.baselines import PhysicsPredictor, RigidPredictor
from obb_fabric_predictor.msd import load_msd, shipped_params
from obb_fabric_predictor.rollout import Predictor

#: File name of the shipped OBB-Transformer checkpoint in models/.
SHIPPED_CHECKPOINT = 'obb_transformer.pt'


def shipped_checkpoint() -> pathlib.Path:
    """Return the path of the shipped checkpoint (it may not exist in a fresh checkout)."""
    return models_dir() / SHIPPED_CHECKPOINT


#: Predictors named by a word rather than a checkpoint path (optionally 'NAME:ARGUMENT').
NAMED_PREDICTORS = ('rigid', 'physics', 'msd')


def is_named_predictor(spec: str) -> bool:
    """Tell 'rigid', 'physics[:FABRIC]' and 'msd[:FILE]' (no path to resolve) from a path."""
    return spec.partition(':')[0] in NAMED_PREDICTORS


def load_predictor(spec: str, device: str = 'cpu', precision: str = 'float32') -> Predictor:
    """Return the predictor named by `spec`.

    'rigid': the fabric hanging rigidly from the endpoint (baselines.RigidPredictor);
    'physics' or 'physics:FABRIC' (B, C, D, 'B-L', ...; default A): the digital twin's cloth
    physics with nominal parameters;
    'msd' or 'msd:FILE': the fitted mass-spring-damper sheet (msd.MsdPredictor; parameters from
    models/msd.json or FILE);
    a PointLSTM checkpoint (point_lstm.save_point_lstm): point_lstm.PointLSTMPredictor;
    anything else: the path of a checkpoint written by `obb-fabric train`, its layers run in
    `precision` ('float32' or 'bfloat16', see checkpoint.LearnedPredictor).
    Raises FileNotFoundError or ValueError with a clear message for a missing or incompatible
    checkpoint.
    """
    if spec == 'rigid':
        return RigidPredictor()
    if spec == 'physics' or spec.startswith('physics:'):
        return PhysicsPredictor(spec.partition(':')[2] or 'A')
    if spec == 'msd' or spec.startswith('msd:'):
        return load_msd(spec.partition(':')[2] or shipped_params())
    from obb_fabric_predictor.point_lstm import is_point_lstm_checkpoint, load_point_lstm
    if is_point_lstm_checkpoint(spec):
        return load_point_lstm(spec, device)
    from obb_fabric_predictor.checkpoint import load_learned_predictor
    return load_learned_predictor(spec, device=device, precision=precision)


def resolve_model(spec: str = '') -> str:
    """Return the predictor spec for load_predictor.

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

    device and precision apply to a learned model (load_predictor).
    """
    resolved = resolve_model(spec)
    return load_predictor(resolved, device=device, precision=precision), resolved


def load_for_node(node: str, spec: str, device: str, precision: str, threads: int,
                  fatal) -> tuple:
    """Load the predictor of a node's `model` parameter (load_model); return (it, spec used).

    One that cannot load is reported with fatal(message) and stops the node: SystemExit
    naming it. A learned model's torch then runs on `threads` CPU threads.
    """
    try:
        predictor, resolved = load_model(spec, device, precision)
    except (FileNotFoundError, ValueError, NotImplementedError) as exc:
        fatal(f'cannot load the predictor: {exc}')
        raise SystemExit(f'{node}: cannot load the predictor: {exc}') from exc
    torch = sys.modules.get('torch')      # loaded by a checkpoint, not by the baselines
    if torch is not None:
        torch.set_num_threads(threads)
    return predictor, resolved
