"""Robot endpoint trajectories of the transport (paper IV-A): two quintics joined at p_c.

The first quintic runs from the start p_s (at rest) to the control point p_c, which it passes
with the velocity v_c = (v_c^x, 0, 0) and zero acceleration (eq. 7); the second from p_c to the
goal p_g (at rest) (eq. 8). The times follow from v_c^x alone (eqs 7c, 8c):
t_c = 2 (p_c^x - p_s^x) / v_c^x and t_g = 2 (p_g^x - p_s^x) / v_c^x, so every candidate of one
transport ends at the same t_g and their samples line up in time.

Eq. 9c is printed as p_s^z >= p_c^z = p_g^z, which contradicts the search area (eq. 10b:
z_min = p_s^z), Table III (p_c^z above p_s^z = p_g^z) and the paper's path length of case 2;
it is read as p_c^z >= p_s^z = p_g^z. For the 3D scenario (`planar=False`) eqs 9b and 9c are
dropped: the quintic is the same per axis, with p_s, p_c, p_g anywhere, and only eq. 9a (which
makes t_c and t_g well defined) is kept.

Everything is batched: `control` may be one point (3,) or many (B, 3); sampled arrays then carry
the same leading shape. Units: m, s, m/s, m/s^2; frame base_link.
"""

import numpy as np

from obb_fabric.cell_geometry import CONTROL_VELOCITY_X

#: Tolerance of the equalities of eq. 9 [m].
EQUALITY_TOLERANCE = 1e-6
#: Composite Gauss-Legendre rule of the path length: sub-intervals per segment and nodes each.
_LENGTH_SUBINTERVALS = 16
_LENGTH_NODES = 8
_POWERS = np.arange(6)


class TrajectoryConstraintError(ValueError):
    """A transport trajectory violates one of the constraints of eqs 7c and 9.

    `constraint` names it ('eq7c', 'eq9a', 'eq9b' or 'eq9c'); `index` is the first offending
    candidate of a batch (None for a single control point).
    """

    def __init__(self, constraint: str, detail: str, index=None):
        where = '' if index is None else f' (candidate {index})'
        super().__init__(f'{constraint} violated{where}: {detail}')
        self.constraint = constraint
        self.index = index


def _quintic_coefficients(p0, v0, p1, v1, duration):
    """Coefficients c_0..c_5 (..., 6, 3) of a quintic from (p0, v0, a=0) to (p1, v1, a=0)."""
    T = np.asarray(duration)[..., None]
    h = p1 - p0
    terms = np.broadcast_arrays(
        p0,
        v0,
        np.zeros_like(h),
        (20 * h - (8 * v1 + 12 * v0) * T) / (2 * T**3),
        (-30 * h + (14 * v1 + 16 * v0) * T) / (2 * T**4),
        (12 * h - 6 * (v1 + v0) * T) / (2 * T**5),
    )
    return np.stack(terms, axis=-2)


def _evaluate(coefficients, tau):
    """Position, velocity, acceleration (..., T, 3) of quintics (..., 6, 3) at local times tau."""
    tau = tau[..., None]
    position = (tau ** _POWERS) @ coefficients
    velocity = (_POWERS[1:] * tau ** _POWERS[:-1]) @ coefficients[..., 1:, :]
    acceleration = ((_POWERS[2:] * _POWERS[1:-1]) * tau ** _POWERS[:-2]) @ coefficients[..., 2:, :]
    return position, velocity, acceleration


def _check_constraints(start, control, goal, control_velocity_x, planar):
    """Raise TrajectoryConstraintError for the first violated constraint."""
    single = control.ndim == 1
    control = np.atleast_2d(control)

    def fail(name, mask, detail):
        bad = np.flatnonzero(mask)
        if bad.size:
            raise TrajectoryConstraintError(name, detail, None if single else int(bad[0]))

    if not control_velocity_x < 0:
        raise TrajectoryConstraintError('eq7c', f'v_c^x = {control_velocity_x} m/s must be < 0')
    if not start[0] > goal[0]:
        raise TrajectoryConstraintError('eq9a', f'p_s^x = {start[0]} m must exceed '
                                        f'p_g^x = {goal[0]} m')
    fail('eq9a', ~((start[0] > control[:, 0]) & (control[:, 0] > goal[0])),
         f'need p_s^x ({start[0]} m) > p_c^x > p_g^x ({goal[0]} m)')
    if not planar:
        return
    if abs(start[1] - goal[1]) > EQUALITY_TOLERANCE:
        raise TrajectoryConstraintError('eq9b', f'p_s^y = {start[1]} m != p_g^y = {goal[1]} m')
    fail('eq9b', np.abs(control[:, 1] - start[1]) > EQUALITY_TOLERANCE,
         f'need p_c^y = p_s^y = {start[1]} m')
    if abs(start[2] - goal[2]) > EQUALITY_TOLERANCE:
        raise TrajectoryConstraintError('eq9c', f'p_s^z = {start[2]} m != p_g^z = {goal[2]} m')
    fail('eq9c', control[:, 2] < start[2] - EQUALITY_TOLERANCE,
         f'need p_c^z >= p_s^z = {start[2]} m')


class TransportTrajectory:
    """One or a batch of endpoint trajectories p_s -> p_c -> p_g sharing p_s, p_g and v_c^x.

    control: (3,) for one trajectory or (B, 3) for a batch of candidates [m, base_link].
    planar: enforce eq. 9 in full (2D scenario); False drops eqs 9b and 9c (3D scenario).
    Raises TrajectoryConstraintError when a constraint is violated.
    """

    def __init__(self, start, control, goal, control_velocity_x=CONTROL_VELOCITY_X,
                 planar=True):
        self.start = np.asarray(start, dtype=float).reshape(3)
        self.control = np.asarray(control, dtype=float)
        self.goal = np.asarray(goal, dtype=float).reshape(3)
        if self.control.shape[-1:] != (3,) or self.control.ndim > 2:
            raise ValueError(f'control must be (3,) or (B, 3), got {self.control.shape}')
        self.control_velocity_x = float(control_velocity_x)
        self.planar = bool(planar)
        _check_constraints(self.start, self.control, self.goal, self.control_velocity_x, planar)
        v_c = np.array([self.control_velocity_x, 0.0, 0.0])
        #: Time at the control point t_c [s] (eq. 7c): () or (B,).
        self.control_time = 2 * (self.control[..., 0] - self.start[0]) / self.control_velocity_x
        #: Time at the goal t_g [s] (eq. 8c), the same for every candidate.
        self.duration = float(2 * (self.goal[0] - self.start[0]) / self.control_velocity_x)
        rest = np.zeros(3)
        self._first = _quintic_coefficients(self.start, rest, self.control, v_c,
                                            self.control_time)
        self._second = _quintic_coefficients(self.control, v_c, self.goal, rest,
                                             self.duration - self.control_time)

    @property
    def control_velocity(self) -> np.ndarray:
        """Endpoint velocity at the control point v_c (3,) [m/s, base_link]."""
        return np.array([self.control_velocity_x, 0.0, 0.0])

    @property
    def batch_shape(self) -> tuple:
        """() for one trajectory, (B,) for a batch."""
        return self.control.shape[:-1]

    def __len__(self) -> int:
        """Return the number of trajectories in a batch."""
        if not self.batch_shape:
            raise TypeError('a single TransportTrajectory has no len()')
        return self.batch_shape[0]

    def __getitem__(self, index) -> 'TransportTrajectory':
        """Return the index-th trajectory of a batch (a sub-batch for a slice or index array)."""
        if not self.batch_shape:
            raise TypeError('a single TransportTrajectory cannot be indexed')
        return TransportTrajectory(self.start, self.control[index], self.goal,
                                   self.control_velocity_x, self.planar)

    def sample(self, times):
        """Positions, velocities, accelerations at `times` (T,) [s]: each (*batch, T, 3).

        Times before 0 or after t_g hold the start or goal at rest.
        """
        t = np.clip(np.asarray(times, dtype=float), 0.0, self.duration)
        t_c = self.control_time[..., None]
        first = _evaluate(self._first, np.minimum(t, t_c))
        second = _evaluate(self._second, np.maximum(t - t_c, 0.0))
        on_first = (t < t_c)[..., None]
        return tuple(np.where(on_first, a, b) for a, b in zip(first, second, strict=True))

    def sample_times(self, rate_hz: float, include_end=True) -> np.ndarray:
        """Return the times k / rate_hz from 0 up to t_g [s]; include_end appends t_g itself."""
        times = np.arange(0.0, self.duration, 1.0 / rate_hz)
        if include_end and (times.size == 0 or self.duration - times[-1] > 1e-9):
            times = np.append(times, self.duration)
        return times

    def sample_uniform(self, rate_hz: float, include_end=True):
        """Sample at `rate_hz` [Hz]: (times (T,), positions, velocities, accelerations)."""
        times = self.sample_times(rate_hz, include_end)
        return (times, *self.sample(times))

    def path_length(self):
        """Length of the endpoint path [m]: float, or (B,) for a batch.

        Composite Gauss-Legendre quadrature of the speed on each segment (the speed is the
        square root of a polynomial, smooth on each segment): error well below 1e-9 m.
        """
        nodes, weights = np.polynomial.legendre.leggauss(_LENGTH_NODES)
        edges = np.linspace(0.0, 1.0, _LENGTH_SUBINTERVALS + 1)
        half = np.diff(edges) / 2
        u = ((edges[:-1] + half)[:, None] + half[:, None] * nodes).ravel()
        w = (half[:, None] * weights).ravel()
        length = 0.0
        for coefficients, duration in ((self._first, self.control_time),
                                       (self._second, self.duration - self.control_time)):
            tau = np.asarray(duration)[..., None] * u
            _, velocity, _ = _evaluate(coefficients, tau)
            speed = np.linalg.norm(velocity, axis=-1)
            length = length + np.asarray(duration) * (speed @ w)
        return float(length) if np.ndim(length) == 0 else length

    def max_height(self):
        """Highest endpoint z on the path [m, base_link]: float or (B,).

        v_c has no z component, so z rises or falls monotonically on each segment (a quintic
        between two points at rest in z): the highest z is one of p_s^z, p_c^z, p_g^z.
        """
        height = np.maximum(np.maximum(self.start[2], self.goal[2]), self.control[..., 2])
        return float(height) if np.ndim(height) == 0 else height


#: Naive transport's timing: peak speed [m/s] (|v_c^x| of the paper's transport) and peak
#: acceleration [m/s^2] of each straight leg, and the hold before the lowering [s]. The move's
#: stop leaves a slow swing (about 2.9 s a period on twin 'v2'); after a 1 s hold the fabric
#: is lowered into its first back-swing, 167-217 mm toward the start past its place at rest
#: (fabrics A-D; it touched boxes near the goal in session 4), after a 3 s hold that peak
#: passes above the boxes and the next reaches 79-149 mm (issue 14; the planner keeps the
#: naive path off boxes within planner.NAIVE_SWING_REACH of the goal).
NAIVE_SPEED = 0.8
NAIVE_ACCELERATION = 2.0
NAIVE_DWELL = 3.0
#: Peak speed and acceleration of a rest-to-rest quintic (minimum jerk) over length L and time T
#: are these factors times L / T and L / T^2.
_MIN_JERK_SPEED = 1.875
_MIN_JERK_ACCELERATION = 10 / np.sqrt(3)


class LiftMoveLower:
    """The naive lift-move-lower transport (paper V-C3) as a timed endpoint trajectory.

    waypoints (N, 3) [m, base_link]: straight legs between them, each a rest-to-rest quintic
    (minimum jerk) timed so that its peak speed is at most `speed` [m/s] and its peak
    acceleration at most `acceleration` [m/s^2]; the robot stops at every corner, and before
    the last leg (the lowering) holds for `dwell` [s], so that the fabric's swing from the
    move dies down before it is lowered past an obstacle near the goal. Offers what a
    TransportTrajectory offers the planner and the twin: `start`, `goal`, `duration`,
    `sample`, `sample_uniform`, `path_length`, `max_height`; `control` is the highest corner
    above the goal and `control_velocity_x` 0 (the plan message's fields).
    """

    batch_shape = ()
    planar = True
    control_velocity_x = 0.0

    def __init__(self, waypoints, speed: float = NAIVE_SPEED,
                 acceleration: float = NAIVE_ACCELERATION, dwell: float = NAIVE_DWELL):
        self.waypoints = np.asarray(waypoints, dtype=float).reshape(-1, 3)
        self.start, self.goal = self.waypoints[0].copy(), self.waypoints[-1].copy()
        self.control = self.waypoints[-2].copy() if len(self.waypoints) > 2 else self.goal
        legs = np.linalg.norm(np.diff(self.waypoints, axis=0), axis=1)
        durations = np.maximum(_MIN_JERK_SPEED * legs / speed,
                               np.sqrt(_MIN_JERK_ACCELERATION * legs / acceleration))
        keep = np.flatnonzero(legs > EQUALITY_TOLERANCE)
        starts, ends, times = [], [], []
        for n, i in enumerate(keep):   # each leg; a hold before the last (the lowering)
            starts.append(self.waypoints[i])
            ends.append(self.waypoints[i + 1])
            times.append(durations[i])
            if dwell > 0 and n == len(keep) - 2:
                starts.append(self.waypoints[i + 1])
                ends.append(self.waypoints[i + 1])
                times.append(dwell)
        self._from = np.array(starts).reshape(-1, 3)
        self._to = np.array(ends).reshape(-1, 3)
        self._durations = np.array(times, dtype=float)
        self._begins = np.concatenate([[0.0], np.cumsum(self._durations)])
        self.duration = float(self._begins[-1])

    @property
    def control_velocity(self) -> np.ndarray:
        """Zero: the naive transport stops at every corner [m/s]."""
        return np.zeros(3)

    def sample(self, times):
        """Positions, velocities, accelerations (T, 3) at `times` (T,) [s]; at rest outside."""
        t = np.clip(np.asarray(times, dtype=float), 0.0, self.duration)
        if not len(self._durations):
            zeros = np.zeros(t.shape + (3,))
            return zeros + self.start, zeros, zeros.copy()
        leg = np.clip(np.searchsorted(self._begins, t, side='right') - 1, 0,
                      len(self._durations) - 1)
        duration = self._durations[leg]
        u = np.clip((t - self._begins[leg]) / duration, 0.0, 1.0)[:, None]
        delta = (self._to - self._from)[leg]
        s = u**3 * (10 - 15 * u + 6 * u**2)
        ds = 30 * u**2 * (1 - u) ** 2 / duration[:, None]
        dds = 60 * u * (1 - u) * (1 - 2 * u) / duration[:, None] ** 2
        return self._from[leg] + s * delta, ds * delta, dds * delta

    def sample_times(self, rate_hz: float, include_end=True) -> np.ndarray:
        """Return the times k / rate_hz from 0 up to the duration [s] (see TransportTrajectory)."""
        return TransportTrajectory.sample_times(self, rate_hz, include_end)

    def sample_uniform(self, rate_hz: float, include_end=True):
        """Sample at `rate_hz` [Hz]: (times (T,), positions, velocities, accelerations)."""
        times = self.sample_times(rate_hz, include_end)
        return (times, *self.sample(times))

    def path_length(self) -> float:
        """Length of the polyline [m]."""
        return float(np.linalg.norm(np.diff(self.waypoints, axis=0), axis=1).sum())

    def max_height(self) -> float:
        """Highest endpoint z [m, base_link]."""
        return float(self.waypoints[:, 2].max())
