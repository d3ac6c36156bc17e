"""The hard-to-estimate factors of the paper (I, III): airflow and per-trial fabric variation.

Both are drawn from one seeded generator per trial, so a trial is reproducible from its seed
and 20 repeats of one trajectory with different seeds spread like the paper's Fig. 10. Their
sizes are scaled by one `variation` factor (1.0 = the calibrated default, 0.0 = nominal fabric
in still air); docs/digital-twin.md gives the calibration.
"""

from dataclasses import dataclass

import numpy as np

#: Calibrated standard deviations at variation = 1.0 (see docs/digital-twin.md).
AIR_SPEED_STD = 0.065           # ambient air, per horizontal axis [m/s]
AIR_VERTICAL_RATIO = 0.3        # vertical air speed relative to horizontal
AIR_BAND_HZ = (0.1, 0.8)        # frequency band of the slow airflow [Hz]
AIR_COMPONENTS = 3              # sinusoids per axis
MASS_STD = 0.08                 # relative, whole piece (cut, humidity)
NODE_MASS_STD = 0.08            # relative, per node (non-uniform fabric)
BENDING_LOG_STD = 0.4           # log-normal, bending rigidity
STIFFNESS_LOG_STD = 0.32        # log-normal, in-plane stiffness
DRAG_STD = 0.08                 # relative, normal-force coefficient
ATTACH_STD = np.array([0.0024, 0.0024, 0.0016])  # where the clamp grips the fabric [m]
ATTACH_YAW_STD = np.radians(0.8)                # how straight it grips [rad]


class Airflow:
    """Slowly varying, spatially uniform ambient air velocity [m/s, base_link].

    A mean draft plus a few sinusoids per axis in AIR_BAND_HZ, all drawn from `rng`.
    """

    def __init__(self, rng: np.random.Generator, speed_std: float):
        scale = speed_std * np.array([1.0, 1.0, AIR_VERTICAL_RATIO])
        self.mean = 0.5 * scale * rng.standard_normal(3)
        self.frequency = rng.uniform(*AIR_BAND_HZ, size=(AIR_COMPONENTS, 3))
        self.phase = rng.uniform(0.0, 2 * np.pi, size=(AIR_COMPONENTS, 3))
        self.amplitude = scale * rng.standard_normal((AIR_COMPONENTS, 3)) / np.sqrt(
            AIR_COMPONENTS)

    @classmethod
    def stack(cls, flows) -> 'Airflow':
        """Return the airflows of a batch as one, called for all at once: (K, 3) [m/s]."""
        stacked = cls.__new__(cls)
        for name in ('mean', 'frequency', 'phase', 'amplitude'):
            setattr(stacked, name, np.stack([getattr(f, name) for f in flows]))
        return stacked

    def __call__(self, t: float) -> np.ndarray:
        """Air velocity (3,) at time t [s] ((K, 3) for a stack)."""
        return self.mean + np.sum(
            self.amplitude * np.sin(2 * np.pi * self.frequency * t + self.phase), axis=-2)


@dataclass(frozen=True)
class TrialVariation:
    """One trial's draw of the hard-to-estimate factors (multipliers are dimensionless)."""

    mass_factor: float
    node_mass_factors: np.ndarray
    bending_factor: float
    stiffness_factor: float
    drag_factor: float
    #: Offset of the grip from the nominal attach point [m, base_link] and its yaw [rad].
    attach_offset: np.ndarray
    attach_yaw: float
    airflow: Airflow

    @classmethod
    def draw(cls, rng: np.random.Generator, shape: tuple, variation: float = 1.0):
        """Draw the factors for a sheet of `shape` (ny, nx) nodes, scaled by `variation`."""
        s = float(variation)
        return cls(
            mass_factor=float(1.0 + s * MASS_STD * rng.standard_normal()),
            node_mass_factors=np.clip(1.0 + s * NODE_MASS_STD * rng.standard_normal(shape),
                                      0.5, 1.5),
            bending_factor=float(np.exp(s * BENDING_LOG_STD * rng.standard_normal())),
            stiffness_factor=float(np.exp(s * STIFFNESS_LOG_STD * rng.standard_normal())),
            drag_factor=float(1.0 + s * DRAG_STD * rng.standard_normal()),
            attach_offset=s * ATTACH_STD * rng.standard_normal(3),
            attach_yaw=float(s * ATTACH_YAW_STD * rng.standard_normal()),
            airflow=Airflow(rng, s * AIR_SPEED_STD),
        )

    @classmethod
    def stack(cls, draws) -> 'TrialVariation':
        """Return the draws of a batch as one: each field with a leading member axis (K, ...)."""
        fields = {name: np.array([getattr(d, name) for d in draws])
                  for name in ('mass_factor', 'node_mass_factors', 'bending_factor',
                               'stiffness_factor', 'drag_factor', 'attach_offset', 'attach_yaw')}
        return cls(**fields, airflow=Airflow.stack([d.airflow for d in draws]))

    def node_masses(self) -> np.ndarray:
        """Return the nodes' mass multipliers (..., ny, nx): the piece's times the node's."""
        return np.asarray(self.mass_factor)[..., None, None] * self.node_mass_factors

    def summary(self) -> dict:
        """Return the scalar factors as a JSON-ready dict."""
        return {
            'mass_factor': self.mass_factor,
            'bending_factor': self.bending_factor,
            'stiffness_factor': self.stiffness_factor,
            'drag_factor': self.drag_factor,
            'attach_offset': self.attach_offset.tolist(),
            'attach_yaw': self.attach_yaw,
            'air_mean': self.airflow.mean.tolist(),
        }


@dataclass(frozen=True)
class Gust:
    """A draught stronger than the calibration saw: air rising to `speed` [m/s] at `time` [s].

    The air velocity (3,) [m/s, base_link] along the unit `direction` ramps from 0 at `time`
    to `speed` at `time + rise` (a smoothstep) and stays there; times are those of the caller
    (the monitored trials: seconds since the start of the motion). A SimCell adds it to the
    drawn airflow (`SimCell.gust`).
    """

    speed: float
    time: float = 0.0
    rise: float = 0.2
    direction: tuple = (-1.0, 0.0, 0.0)

    def __post_init__(self):
        """Reject a rise <= 0 or a zero direction."""
        if not self.rise > 0:
            raise ValueError(f'gust rise must be > 0 s, got {self.rise}')
        if not np.linalg.norm(self.direction) > 0:
            raise ValueError('gust direction must not be zero')

    def __call__(self, t: float) -> np.ndarray:
        """Air velocity (3,) [m/s] at time t [s]."""
        u = min(max((t - self.time) / self.rise, 0.0), 1.0)
        unit = np.asarray(self.direction, dtype=float) / np.linalg.norm(self.direction)
        return self.speed * u**3 * (10 - 15 * u + 6 * u**2) * unit
