"""The safety margin d*_min from a stated collision risk, and the evidence for it (no rclpy).

Split-conformal margin: over n calibration pairs (predicted d_min, observed true-mesh d_min)
of candidates the planner could choose, the score is s = predicted - max(observed, 0) [m]
(positive = optimistic). A candidate touches only when observed <= 0, i.e. s >= predicted; the
planner executes it only when predicted > d*_min. With d*_min = q, the ceil((n + 1)(1 - alpha))-th
smallest score, a new exchangeable pair touches with probability at most P(s > q) <= alpha
(Vovk et al.; Angelopoulos & Bates 2021, eq. 1). The guarantee is marginal over the pairs'
distribution (the scenes and candidates the calibration drew), not conditional on one scene.

The planner's own decision (Learn then Test, Angelopoulos, Bates et al. 2021): the pairs above
are any candidates, but the planner sends the *shortest* candidate predicted above d*_min, a
selection that favours optimistic predictions, and which candidate that is depends on d*_min.
`decision_margin` therefore calibrates per margin m of a fixed grid on the plans chosen with
m, one per calibration scene (the scenes are the exchangeable unit, so the per-pair
dependence within a scene is gone): the loss of a scene is the contact of the candidate sent
with m, or, stricter, 1{its score > m} (a contact needs score >= predicted > m, so this bounds
the contact risk and also counts near misses the model did not foresee); a scene sent the
naive path has its naive execution's contact as its loss. H_m:
risk(m) > alpha has the exact binomial p-value P(Binom(n, alpha) <= k_m); margins are tested
from the largest down and the first not rejected at delta stops the sequence (fixed-sequence
testing, no multiplicity correction), so with probability >= 1 - delta the margin chosen has
risk <= alpha. k = 0 needs n >= log(delta) / log(1 - alpha) scenes (2,995 for alpha = 0.001,
delta = 0.05).

Clopper-Pearson: the exact one-sided upper bound on a collision rate from k collisions in n
executions, the `confidence` quantile of Beta(k + 1, n - k) (k = 0: 1 - (1 - c)^(1/n)).

The calibration file (`<model>.calibration.json`, beside the checkpoint) holds the margin, its
alpha, n, the rank, the scores, its card (data, command) and the SHA-256 of the checkpoint it
was fitted for (`model_sha256`): a retrained checkpoint errs differently, so a file bound to
another checkpoint (or to none) is not used, and the planner falls back to its configured
d*_min with a warning. Units: m.
"""

import hashlib
import json
import math
import pathlib

import numpy as np

#: Default risk: at most one contact in 1,000 transports.
DEFAULT_ALPHA = 0.001
#: Confidence of the Clopper-Pearson bound.
DEFAULT_CONFIDENCE = 0.95
#: Format version of a calibration file.
CALIBRATION_VERSION = 1


class CalibrationError(ValueError):
    """Too few pairs for the requested risk, or a calibration file that cannot be used."""


def conformal_rank(n: int, alpha: float) -> int:
    """Return the finite-sample rank ceil((n + 1)(1 - alpha)) (1-based) of the upper quantile.

    Raises CalibrationError when it exceeds n (the quantile is infinite: n < 1/alpha - 1).
    """
    if not 0.0 < alpha < 1.0:
        raise CalibrationError(f'alpha must be in (0, 1), got {alpha}')
    if n < 1:
        raise CalibrationError('no calibration pairs')
    rank = math.ceil((n + 1) * (1.0 - alpha) - 1e-9)
    if rank > n:
        needed = math.ceil((1.0 - alpha) / alpha - 1e-9)
        raise CalibrationError(f'{n} pairs are too few for alpha = {alpha:g}: the rank '
                               f'ceil((n + 1)(1 - alpha)) = {rank} exceeds n; it needs at least '
                               f'{needed} pairs (or alpha >= {1.0 / (n + 1):.4g})')
    return rank


def scores(predicted, observed) -> np.ndarray:
    """Return the conformal scores predicted - max(observed, 0) [m] (same shapes)."""
    predicted, observed = np.asarray(predicted, float), np.asarray(observed, float)
    if predicted.shape != observed.shape:
        raise ValueError(f'predicted {predicted.shape} and observed {observed.shape} differ')
    if not (np.all(np.isfinite(predicted)) and np.all(np.isfinite(observed))):
        raise ValueError('predicted and observed d_min must be finite')
    return predicted - np.maximum(observed, 0.0)


def conformal_margin(score, alpha: float = DEFAULT_ALPHA) -> tuple:
    """Return (q, rank): the rank-th smallest of `score` [m], rank = conformal_rank(n, alpha)."""
    score = np.sort(np.asarray(score, float).ravel())
    rank = conformal_rank(len(score), alpha)
    return float(score[rank - 1]), rank


def ltt_p_value(k: int, n: int, alpha: float) -> float:
    """Return P(Binom(n, alpha) <= k): the p-value of H: risk > alpha after k losses in n."""
    if n < 1 or not 0 <= k <= n:
        raise ValueError(f'need 0 <= k <= n and n >= 1, got k={k}, n={n}')
    from scipy.stats import binom
    return float(binom.cdf(k, n, alpha))


def score_losses(chosen_scores: dict, naive_contacts: dict | None = None) -> dict:
    """Return {margin: losses (n,) bool}: score > margin, or for the naive path its contact.

    chosen_scores: {margin [m]: scores (n,) [m]} of the candidates chosen with each margin,
    NaN where the naive path was sent; naive_contacts: {margin: (n,) bool}, where that naive
    path touched (None: no loss).
    """
    out = {}
    for m, v in chosen_scores.items():
        v = np.asarray(v, float).ravel()
        loss = np.nan_to_num(v, nan=-np.inf) > m
        if naive_contacts is not None:
            loss |= np.isnan(v) & np.asarray(naive_contacts[m], bool).ravel()
        out[m] = loss
    return out


def decision_margin(losses: dict, alpha: float = DEFAULT_ALPHA,
                    delta: float = 1.0 - DEFAULT_CONFIDENCE) -> tuple:
    """Return (d*_min [m] or None, rows): the smallest margin certified by Learn then Test.

    losses: {margin [m]: (n,) 0/1}, per calibration scene the loss of what the planner sent
    with that margin: a contact of what was sent, or the candidate's score above the margin
    (score_losses). Margins are tested from the largest down
    (module docstring); None when the largest is not certified. rows: per margin, largest
    first, {'margin', 'n', 'losses', 'p_value', 'certified'} (margins after the first failure
    are reported, certified False).
    """
    if not 0.0 < alpha < 1.0 or not 0.0 < delta < 1.0:
        raise CalibrationError(f'alpha and delta must be in (0, 1), got {alpha}, {delta}')
    rows, best, going = [], None, True
    for margin in sorted(losses, reverse=True):
        loss = np.asarray(losses[margin], bool).ravel()
        if not len(loss):
            raise CalibrationError(f'no calibration scene for margin {margin * 1000:.1f} mm')
        p_value = ltt_p_value(int(loss.sum()), len(loss), alpha)
        certified = going and p_value <= delta
        going = certified
        best = margin if certified else best
        rows.append({'margin': float(margin), 'n': int(len(loss)), 'losses': int(loss.sum()),
                     'p_value': p_value, 'certified': bool(certified)})
    return best, rows


def clopper_pearson_upper(k: int, n: int, confidence: float = DEFAULT_CONFIDENCE) -> float:
    """Return the exact one-sided upper `confidence` bound on a rate from k events in n trials."""
    if n < 1 or not 0 <= k <= n:
        raise ValueError(f'need 0 <= k <= n and n >= 1, got k={k}, n={n}')
    if k == n:
        return 1.0
    from scipy.stats import beta
    return float(beta.ppf(confidence, k + 1, n - k))


def calibration_path(model) -> pathlib.Path:
    """Return the calibration file beside checkpoint `model`: X.pt -> X.calibration.json."""
    model = pathlib.Path(model)
    return model.with_name(model.stem + '.calibration.json')


def checkpoint_digest(model) -> str:
    """Return the SHA-256 (hex) of checkpoint file `model`: what binds a calibration to it."""
    digest = hashlib.sha256()
    with open(model, 'rb') as stream:
        for chunk in iter(lambda: stream.read(1 << 20), b''):
            digest.update(chunk)
    return digest.hexdigest()


def fit(predicted, observed, alpha: float = DEFAULT_ALPHA, card: dict | None = None,
        model_sha256: str | None = None) -> dict:
    """Return the calibration of pairs (predicted, observed) [m] at risk `alpha`.

    The margin is max(q, 0): a pessimistic model gets no negative margin (a larger margin only
    lowers the risk). card: what made it (data, command), stored as given; model_sha256: the
    checkpoint_digest of the model whose predictions these are (resolve_margin uses the file
    only beside that checkpoint).
    """
    score = scores(predicted, observed)
    q, rank = conformal_margin(score, alpha)
    return {'version': CALIBRATION_VERSION, 'margin': max(q, 0.0), 'quantile': q,
            'alpha': alpha, 'n': int(len(score)), 'rank': rank, 'model_sha256': model_sha256,
            'scores': [round(float(v), 7) for v in np.sort(score)], 'card': card or {}}


def save_calibration(path, calibration: dict) -> pathlib.Path:
    """Write a calibration file (JSON)."""
    path = pathlib.Path(path)
    path.write_text(json.dumps(calibration, indent=1) + '\n')
    return path


def load_calibration(path) -> dict:
    """Read and check a calibration file; CalibrationError says what is wrong."""
    path = pathlib.Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise CalibrationError(f'calibration {path}: {error}') from None
    missing = {'version', 'margin', 'alpha', 'n', 'rank'} - set(data)
    if missing:
        raise CalibrationError(f'calibration {path}: missing {sorted(missing)}')
    if data['version'] != CALIBRATION_VERSION:
        raise CalibrationError(f'calibration {path}: version {data["version"]}, expected '
                               f'{CALIBRATION_VERSION}')
    if not (math.isfinite(data['margin']) and data['margin'] >= 0.0):
        raise CalibrationError(f'calibration {path}: margin {data["margin"]} is not >= 0')
    return data


def resolve_margin(model, clearance, configured: float, warn=None) -> tuple:
    """Return (d*_min [m], source) for the planner.

    clearance: 'calibrated' (the calibration file beside checkpoint `model`) or a number [m]
    (explicit, it overrides). A model without a usable calibration file (a named predictor,
    'rigid' or 'physics', included) falls back to `configured` after warn(message). source
    says where the margin came from, e.g. 'calibrated: models/x.calibration.json (alpha 0.01,
    n 600)', 'explicit' or 'configured (no calibration: ...)'.
    """
    if not (isinstance(clearance, str) and clearance == 'calibrated'):
        value = float(clearance)
        if not math.isfinite(value):
            raise ValueError(f'clearance must be a number [m] or calibrated, got {clearance}')
        return value, 'explicit'
    path = calibration_path(model) if model and str(model).endswith('.pt') else None
    if path is None:
        reason = f'predictor {model!r} is not a checkpoint'
    elif not path.is_file():
        reason = f'no calibration file {path}'
    else:
        try:
            data = load_calibration(path)
            _check_bound(data, path, model)
        except CalibrationError as error:
            reason = str(error)
        else:
            how = (f'learn-then-test, alpha {data["alpha"]:g}, delta {data.get("delta", 0):g}, '
                   f'{data["n"]} scenes' if data.get('rule') == 'learn-then-test' else
                   f'alpha {data["alpha"]:g}, n {data["n"]}')
            return float(data['margin']), f'calibrated: {path.name} ({how})'
    message = (f'clearance calibrated: {reason}; using the configured d*_min = '
               f'{configured * 1000:.1f} mm')
    if warn is not None:
        warn(message)
    return float(configured), f'configured (no calibration: {reason})'


def _check_bound(data: dict, path, model) -> None:
    """Raise CalibrationError unless calibration `data` was fitted for checkpoint `model`."""
    bound = data.get('model_sha256')
    if not bound:
        raise CalibrationError(f'calibration {pathlib.Path(path).name} names no checkpoint '
                               '(model_sha256)')
    try:
        actual = checkpoint_digest(model)
    except OSError as error:
        raise CalibrationError(f'checkpoint {model}: {error}') from None
    if bound != actual:
        raise CalibrationError(f'calibration {pathlib.Path(path).name} was fitted for another '
                               f'checkpoint (sha256 {bound[:12]}, {pathlib.Path(model).name} '
                               f'is {actual[:12]})')
