"""Closed-loop trace: equal-length 1-D columns, one ``.npz`` per run plus a ``.json`` of its metadata.

Load a run in one line::

    cols = dict(np.load('runs/rukf_h4_ws2.4_seed0.npz'))          # numpy: name -> (T,) array
    df = pd.DataFrame(dict(np.load('runs/rukf_h4_ws2.4_seed0.npz')))  # pandas

The sidecar ``<same name>.json`` holds the configuration, the summary metrics and the wall time.
"""
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# Column name -> meaning (units). Order is the on-disk order.
COLUMNS = {
    't': 'sample time (s)',
    'theta_ref': 'reference angle (rad)',
    'omega_ref': 'reference velocity (rad/s)',
    'theta': 'true angle (rad)',
    'omega': 'true velocity (rad/s)',
    'angle_measured': 'encoder angle (rad, quantised)',
    'theta_hat': 'estimated angle (rad)',
    'omega_hat': 'estimated velocity (rad/s)',
    'alpha0_hat': 'estimated Coulomb friction (N m)',
    'alpha1_hat': 'estimated Stribeck excess (N m)',
    'alpha2_hat': 'estimated viscous coefficient (N m s/rad)',
    'alpha0_std': 'posterior std of alpha0 (N m)',
    'alpha1_std': 'posterior std of alpha1 (N m)',
    'alpha2_std': 'posterior std of alpha2 (N m s/rad)',
    'friction_true': 'true friction torque (N m)',
    'friction_hat': 'estimated friction torque F_f(omega_hat; alpha_hat) (N m)',
    'friction_std': 'posterior std of the friction torque (N m)',
    'torque': 'applied torque command (N m, after saturation)',
    'compensation': 'friction compensation part of the command (N m)',
    'nis': 'normalised innovation squared of the encoder sample',
    'omega_s_hat': "estimator's Stribeck velocity (rad/s): the estimate, or the fixed setting",
    'omega_s_std': 'first-order posterior std of omega_s (rad/s; 0 when fixed)',
}


@dataclass
class Trace:
    """``columns``: name -> (T,) float array (see :data:`COLUMNS`); ``meta``: JSON-serialisable dict."""

    columns: dict[str, np.ndarray]
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        lengths = {name: np.shape(col) for name, col in self.columns.items()}
        if len({s for s in lengths.values()}) > 1 or any(len(s) != 1 for s in lengths.values()):
            raise ValueError(f'trace columns must be 1-D of equal length, got {lengths}')

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __len__(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0

    @property
    def alpha_hat(self) -> np.ndarray:
        """(T, 3) estimated friction parameters."""
        return np.column_stack([self.columns[f'alpha{i}_hat'] for i in range(3)])

    @property
    def alpha_std(self) -> np.ndarray:
        return np.column_stack([self.columns[f'alpha{i}_std'] for i in range(3)])

    def decimated(self, every: int) -> 'Trace':
        """Every ``every``-th sample (for figures and small files)."""
        if every < 1:
            raise ValueError(f'every must be >= 1, got {every}')
        return Trace({k: v[::every].copy() for k, v in self.columns.items()}, dict(self.meta))

    def save(self, path) -> Path:
        """Write ``<path>.npz`` (compressed columns) and ``<path>.json`` (meta); returns the ``.npz`` path.
        ``path`` may end in ``.npz`` or not (labels such as ``ws2.4`` contain dots, so no suffix games)."""
        npz, meta_path = trace_paths(path)
        npz.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(npz, **self.columns)
        meta_path.write_text(json.dumps(self.meta, indent=2, default=_json_default) + '\n')
        return npz

    @classmethod
    def load(cls, path) -> 'Trace':
        npz, meta_path = trace_paths(path)
        with np.load(npz) as data:
            columns = {k: data[k] for k in data.files}
        meta = json.loads(meta_path.read_text()) if meta_path.exists() else {}
        return cls(columns, meta)


def trace_paths(path):
    """``(<stem>.npz, <stem>.json)`` for ``path`` with or without the ``.npz`` ending."""
    text = str(path)
    stem = text[:-4] if text.endswith('.npz') else text
    return Path(stem + '.npz'), Path(stem + '.json')


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return obj.item()
    if isinstance(obj, tuple):
        return list(obj)
    raise TypeError(f'not JSON-serialisable: {type(obj).__name__}')
