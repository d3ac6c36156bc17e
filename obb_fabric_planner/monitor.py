"""The motion monitor (issue 15): re-predict a running transport from each new fabric box.

The paper plans once, with the fabric at rest, and executes blind. The monitor closes the loop
during the motion. On every new observed box it predicts the rest of the running motion from
the last L observed boxes and endpoint states (the predictor's window, docs/predictor.md) and
its d_min against the obstacles; when that falls below the margin it weighs, in ONE batched
rollout with the running motion:

- replanned tails, more lift before the obstacle: a two-quintic plan is blended
  (`BlendTail`) into the same transport through a higher control point, from the splice
  point, so position, velocity and acceleration stay continuous there and the motion becomes
  one of the family the predictor was trained on; any other motion (the naive path) gets an
  extra lift (`LiftTail`), lowered again straight down above the goal;
- controlled stops (`StopTail`): the running motion slowed to rest along its own path, its
  clock ramped from 1 to 0 by a smoothstep (continuous p, v, a), over a few stopping times;
- going on.

The stops and going on are predicted by the predictor itself. The replanned tails are
predicted, by default, as the running motion's predicted boxes carried along by the tail's
extra endpoint displacement (`tail_prediction: displaced`): the shipped Transformer, asked for
a tail blended in mid-flight (a motion it never saw in training), predicts every extra lift
to bring the fabric closer to the obstacle (case 2 under a gust, the frame at 0.35 s: going on
19.8 mm, 20 / 40 / 70 mm more lift 13.2 / 8.1 / 3.0 mm), where the twin's nominal physics
and the fitted mass-spring-damper sheet both predict 15-20 mm more clearance for them.

`Monitor.decide` returns a `Decision`: going on while it is predicted no more than
`tolerance` below the margin (the scatter of a nominal motion's re-predictions), else the
replanned tail with the least extra lift among those predicted safe (the transport still
reaches the goal, on the shortest safe path), else going on unless it is predicted to touch,
and then the predicted safest of the best tail, the best stop and going on, where an
alternative must be predicted clearly better (`min_gain`) and a stop, which abandons the
transport, must be predicted not to touch. Every motion
here has `duration` [s] and `sample(times) -> (p, v, a)` (T, 3) each, like
`TransportTrajectory` and `LiftMoveLower`; times are seconds since the start of the running
trajectory, positions metres in base_link. No rclpy: the node (motion_monitor_node), the
twin's monitored trials (obb_fabric_app.monitored_trial) and `obb-fabric bench monitor` share
this module.
"""

import dataclasses
import time

import numpy as np

from obb_fabric.cell_geometry import CLEARANCE_THRESHOLD, SETTLE_TIME
from obb_fabric.clearance import clearance
from obb_fabric.trajectory import TransportTrajectory
from obb_fabric_predictor.rollout import CAMERA_PERIOD

#: Actions of a decision (the constants of obb_fabric_msgs/MonitorDecision).
CONTINUE, REPLAN, STOP = 'continue', 'replan', 'stop'
#: How replanned tails are predicted (MonitorSettings.tail_prediction).
TAIL_PREDICTIONS = ('displaced', 'rollout')
#: Sampling rate of the numerical path length and of the acceleration check [Hz].
CHECK_RATE = 500.0


def smoothstep(u):
    """Return the quintic smoothstep s(u) and its derivatives s', s'' on u clipped to [0, 1].

    s(0) = 0, s(1) = 1, and s', s'' vanish at both ends, so a motion blended with it keeps
    its position, velocity and acceleration continuous.
    """
    u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    return (u**3 * (10 - 15 * u + 6 * u**2), 30 * u**2 * (1 - u) ** 2,
            60 * u * (1 - u) * (1 - 2 * u))


def path_length(motion, rate: float = CHECK_RATE) -> float:
    """Length of a motion's endpoint path [m], a polyline of samples at `rate` [Hz]."""
    times = np.append(np.arange(0.0, motion.duration, 1.0 / rate), motion.duration)
    return float(np.linalg.norm(np.diff(motion.sample(times)[0], axis=0), axis=1).sum())


class LiftTail:
    """`base` with an extra lift from `start` [s]: it rises by `lift` [m] over `rise` [s].

    The lift holds until the base motion ends (at rest at its goal), then falls back over
    `fall` [s], so the tail lowers straight down onto the base's goal: duration = the base's
    + `fall` (or later, when the rise ends after the base). Before `start` it is the base
    exactly; at `start` the added lift and its first two derivatives are zero.
    """

    def __init__(self, base, start: float, lift: float, rise: float, fall: float):
        self.base, self.start_time = base, float(start)
        self.lift, self.rise, self.fall = float(lift), float(rise), float(fall)
        self.fall_start = max(float(base.duration), self.start_time + self.rise)
        self.duration = self.fall_start + self.fall
        self.start, self.goal = base.start, base.goal

    def sample(self, times):
        """Positions, velocities, accelerations (T, 3) at `times` (T,) [s]."""
        t = np.asarray(times, dtype=float)
        p, v, a = (np.array(x, dtype=float) for x in self.base.sample(t))
        up, dup, ddup = smoothstep((t - self.start_time) / self.rise)
        down, ddown, dddown = smoothstep((t - self.fall_start) / self.fall)
        p[..., 2] += self.lift * (up - down)
        v[..., 2] += self.lift * (dup / self.rise - ddown / self.fall)
        a[..., 2] += self.lift * (ddup / self.rise**2 - dddown / self.fall**2)
        return p, v, a

    def moved(self, start: float) -> 'LiftTail':
        """Return the same tail starting at `start` [s] instead."""
        return LiftTail(self.base, start, self.lift, self.rise, self.fall)

    def describe(self) -> str:
        """Return a short label, e.g. 'lift 60 mm over 0.30 s'."""
        return f'lift {self.lift * 1000:.0f} mm over {self.rise:.2f} s'


class BlendTail:
    """`base` blended into another transport `target` from `start` [s] over `rise` [s].

    p = base + s (target - base) with s = smoothstep((t - start) / rise), so position,
    velocity and acceleration are the base's at `start` and the target's from start + rise:
    the running plan turns into another candidate of its own family (two quintics through a
    higher control point, the motions the predictor was trained on) and ends at its goal.
    lift [m]: how much higher the target's control point is than the base's (its label).
    """

    def __init__(self, base, target, start: float, rise: float, lift: float = 0.0):
        self.base, self.target, self.lift = base, target, float(lift)
        self.start_time, self.rise = float(start), float(rise)
        self.duration = max(float(base.duration), float(target.duration),
                            self.start_time + self.rise)
        self.start, self.goal = base.start, target.goal
        self.control = target.control

    def sample(self, times):
        """Positions, velocities, accelerations (T, 3) at `times` (T,) [s]."""
        t = np.asarray(times, dtype=float)
        pb, vb, ab = (np.asarray(x, dtype=float) for x in self.base.sample(t))
        pt, vt, at = (np.asarray(x, dtype=float) for x in self.target.sample(t))
        s, ds, dds = (x[..., None] for x in smoothstep((t - self.start_time) / self.rise))
        ds, dds = ds / self.rise, dds / self.rise**2
        dp, dv, da = pt - pb, vt - vb, at - ab
        return (pb + s * dp, vb + s * dv + ds * dp, ab + s * da + 2 * ds * dv + dds * dp)

    def moved(self, start: float) -> 'BlendTail':
        """Return the same tail starting at `start` [s] instead."""
        return BlendTail(self.base, self.target, start, self.rise, self.lift)

    def describe(self) -> str:
        """Return a short label, e.g. 'control (50, 450, -940) mm over 0.25 s'."""
        c = np.round(np.asarray(self.control) * 1000).astype(int).tolist()
        return f'control ({c[0]}, {c[1]}, {c[2]}) mm over {self.rise:.2f} s'


class StopTail:
    """`base` slowed to rest along its own path from `start` [s] over `stop_time` [s].

    Its clock tau runs at the rate r = 1 - s((t - start) / stop_time) (s the smoothstep), so
    p(t) = base(tau(t)), v = base'(tau) r, a = base''(tau) r^2 + base'(tau) r'; the arm comes
    to rest at start + stop_time, at the base's position of time start + stop_time / 2, and
    never leaves the planned path. Peak deceleration about 1.9 |v| / stop_time.
    """

    def __init__(self, base, start: float, stop_time: float):
        self.base, self.start_time, self.stop_time = base, float(start), float(stop_time)
        self.duration = self.start_time + self.stop_time
        self.start = base.start
        self.goal = np.asarray(base.sample(np.array([self.start_time + 0.5 * self.stop_time]))[0]
                               ).reshape(-1, 3)[0]

    def sample(self, times):
        """Positions, velocities, accelerations (T, 3) at `times` (T,) [s]."""
        t = np.asarray(times, dtype=float)
        x = np.clip(t - self.start_time, 0.0, self.stop_time)
        u = x / self.stop_time
        # integral of s(u) du = u^4 (5/2 - 3u + u^2): the distance the clock lost so far
        tau = np.where(t < self.start_time, t,
                       self.start_time + x - self.stop_time * u**4 * (2.5 - 3 * u + u**2))
        s, ds, _ = smoothstep(u)
        rate = np.where(t < self.start_time, 1.0, 1.0 - s)[..., None]
        drate = np.where(t < self.start_time, 0.0, -ds / self.stop_time)[..., None]
        p, v, a = (np.asarray(q, dtype=float) for q in self.base.sample(tau))
        return p, v * rate, a * rate**2 + v * drate

    def moved(self, start: float) -> 'StopTail':
        """Return the same stop starting at `start` [s] instead."""
        return StopTail(self.base, start, self.stop_time)

    def describe(self) -> str:
        """Return a short label, e.g. 'stop over 0.40 s'."""
        return f'stop over {self.stop_time:.2f} s'


class SampledMotion:
    """A motion given by its samples (a plan message's): t (N,) [s], p, v, a (N, 3).

    Linear interpolation between the samples (8 ms apart in a plan message: under 0.1 mm
    from the quintic at the bridge's 15 m/s^2); at rest at the ends outside them.
    """

    def __init__(self, t, p, v, a):
        self.t = np.asarray(t, dtype=float)
        self.p, self.v, self.a = (np.asarray(x, dtype=float).reshape(-1, 3) for x in (p, v, a))
        if len(self.t) < 2 or np.any(np.diff(self.t) <= 0):
            raise ValueError('a sampled motion needs >= 2 samples at increasing times')
        self.duration = float(self.t[-1] - self.t[0])
        self.start, self.goal = self.p[0].copy(), self.p[-1].copy()

    def sample(self, times):
        """Positions, velocities, accelerations (T, 3) at `times` (T,) [s]."""
        t = np.clip(np.asarray(times, dtype=float) + self.t[0], self.t[0], self.t[-1])
        inside = ((t > self.t[0]) & (t < self.t[-1]))[..., None]
        return tuple(np.stack([np.interp(t, self.t, x[:, k]) for k in range(3)], axis=-1)
                     * (1.0 if i == 0 else inside)
                     for i, x in enumerate((self.p, self.v, self.a)))


def tail_samples(motion, begin: float, cycle: float) -> tuple:
    """Sample `motion` from `begin` [s] to its end every `cycle` [s], its end included.

    Returns (times from `begin` (T,) [s], p, v, a (T, 3)): what a SpliceTrajectory tail holds.
    """
    times = np.append(np.arange(begin, motion.duration - 1e-9, cycle), motion.duration)
    return (times - begin, *motion.sample(times))


def plan_time(motion, position, after: float = 0.0, rate: float = CHECK_RATE) -> float:
    """Return the time [s] >= `after` at which `motion` is nearest `position` [m].

    How far along its trajectory the robot is, from where its endpoint is: the first time
    within 10 um of the nearest point (a hold is entered, not left).
    """
    times = np.arange(max(after, 0.0), motion.duration + 1.0 / rate, 1.0 / rate)
    gaps = np.linalg.norm(motion.sample(times)[0] - np.asarray(position, float), axis=-1)
    return float(times[np.flatnonzero(gaps <= gaps.min() + 1e-5)[0]])


def plan_of(motion):
    """Return the plan a (possibly spliced) motion started from: the base of every tail."""
    while isinstance(motion, LiftTail | BlendTail | StopTail):
        motion = motion.base
    return motion


@dataclasses.dataclass(frozen=True)
class MonitorSettings:
    """What the monitor weighs, and against what.

    margin [m]: the predicted d_min below which it acts; lead_time [s]: from the camera
    frame's stamp to the splice point (more than the decision's latency plus the bridge's
    splice lead); lifts [m] x rise_times [s]: the replanned tails (the control point that
    much higher, reached over that time); fall_time [s]: a LiftTail's lowering onto the
    goal; stop_times [s]: the controlled stops; settle_time [s]: how long after the arm
    stops the fabric is still predicted (it swings); period [s]: the predictor's step;
    max_acceleration [m/s^2] and max_height [m, base_link]: tails beyond the bridge's
    acceleration limit or the workspace's top are left out; tail_prediction: how the
    replanned tails are predicted, 'displaced' (the running motion's predicted boxes moved by
    the tail's extra endpoint displacement: the fabric carried along with the clamp) or
    'rollout' (the predictor on the tail itself; see the module docstring); min_gain [m]:
    with no alternative predicted safe, how much better than going on one must be predicted
    to be chosen; stop_below [m]: with no tail predicted safe, a tail or a stop only when
    going on is predicted this close or closer (0: touching), a stop only when it is
    predicted not to touch; tolerance [m]: going on is
    kept while its predicted d_min >= margin - tolerance. A plan is the shortest candidate
    predicted just above the margin, and its re-predictions during a nominal motion scatter
    by a few mm around the plan's prediction (the window's perception noise and the fabric's
    own variation): acting on every dip below the margin lifts most nominal transports (case 2
    on 'v1': 19 of 20). A tail chosen must still be predicted >= margin.
    """

    margin: float = CLEARANCE_THRESHOLD
    lead_time: float = 0.1
    lifts: tuple = (0.02, 0.04, 0.07)
    rise_times: tuple = (0.25,)
    fall_time: float = 0.6
    stop_times: tuple = (0.3, 0.6)
    settle_time: float = SETTLE_TIME
    period: float = CAMERA_PERIOD
    max_acceleration: float = 15.0
    max_height: float = -0.7
    tail_prediction: str = 'displaced'
    min_gain: float = 0.003
    stop_below: float = 0.0
    tolerance: float = 0.006

    def __post_init__(self):
        """Reject settings no monitor can run with, naming them."""
        if self.tail_prediction not in TAIL_PREDICTIONS:
            raise ValueError(f'monitor tail_prediction {self.tail_prediction!r}: one of '
                             f'{TAIL_PREDICTIONS}')
        if not self.tolerance >= 0:
            raise ValueError(f'monitor tolerance must be >= 0 m, got {self.tolerance}')
        for name in ('lead_time', 'fall_time', 'period', 'max_acceleration'):
            if not getattr(self, name) > 0:
                raise ValueError(f'monitor setting {name} must be > 0, got {getattr(self, name)}')
        if any(not x > 0 for x in (*self.rise_times, *self.stop_times, *self.lifts)):
            raise ValueError('monitor lifts, rise_times and stop_times must all be > 0')


@dataclasses.dataclass
class Decision:
    """One decision: at frame time `time` [s since the running trajectory's start].

    action: CONTINUE, REPLAN or STOP; d_min [m]: predicted for the rest of the running
    motion; chosen_d_min [m]: of the chosen action; motion: what runs from now on (the running
    motion itself to continue); splice_time [s]: where the new motion leaves the old one
    (nan to continue); alternatives: (label, predicted d_min [m]) of everything weighed;
    compute_time [s]: wall time of the decision.
    """

    time: float
    action: str
    d_min: float
    chosen_d_min: float
    motion: object
    splice_time: float
    reason: str
    alternatives: list
    compute_time: float = 0.0


class Monitor:
    """Re-predicts a running motion and chooses between a new tail, a stop and going on."""

    def __init__(self, predictor, settings: MonitorSettings = MonitorSettings()):
        self.predictor = predictor
        self.settings = settings

    def alternatives(self, motion, splice_time: float) -> list:
        """Return the tails and stops from `splice_time` [s] within the limits."""
        cfg = self.settings
        out = []
        if splice_time < motion.duration:
            for lift in cfg.lifts:
                for rise in cfg.rise_times:
                    tail = self._tail(motion, splice_time, lift, rise)
                    if tail is not None and self._within_limits(tail, splice_time):
                        out.append(tail)
            speed = np.linalg.norm(motion.sample(np.array([splice_time]))[1])
            if speed > 1e-3:
                out += [StopTail(motion, splice_time, s) for s in cfg.stop_times]
        return out

    def _tail(self, motion, splice_time, lift, rise):
        """Return the replanned tail with `lift` [m] more, over `rise` [s] (None: none).

        A two-quintic transport (or a blend into one) is blended into the same transport
        through a control point `lift` higher; any other motion (the naive path) gets a lift.
        """
        family = motion.target if isinstance(motion, BlendTail) else motion
        if not isinstance(family, TransportTrajectory):
            return LiftTail(motion, splice_time, lift, rise, self.settings.fall_time)
        control = np.asarray(family.control, dtype=float) + [0.0, 0.0, lift]
        if control[2] > self.settings.max_height:
            return None
        target = TransportTrajectory(family.start, control, family.goal,
                                     family.control_velocity_x, family.planar)
        return BlendTail(motion, target, splice_time, rise, lift)

    def _within_limits(self, motion, begin: float) -> bool:
        times = np.arange(begin, motion.duration, 1.0 / CHECK_RATE)
        p, _, a = motion.sample(times)
        return bool(np.all(np.linalg.norm(a, axis=-1) <= self.settings.max_acceleration)
                    and np.all(p[..., 2] <= self.settings.max_height))

    def decide(self, motion, frame_time: float, observed_s, observed_pv, obstacles) -> Decision:
        """Decide on the frame at `frame_time` [s since the running trajectory's start].

        observed_s (L, 7), observed_pv (L, 6): the last L observed boxes and endpoint states,
        one camera period apart, the newest at frame_time; obstacles: BoxObstacles. The rest
        of `motion` and every alternative are predicted in one batched rollout.
        """
        began = time.perf_counter()
        cfg = self.settings
        splice_time = frame_time + cfg.lead_time
        candidates = [motion, *self.alternatives(motion, splice_time)]
        end = max(c.duration for c in candidates) + cfg.settle_time
        steps = int(np.ceil((end - frame_time) / cfg.period - 1e-9))
        if steps <= 0 or not obstacles:
            d_min = np.inf if not obstacles else float('nan')
            return Decision(frame_time, CONTINUE, d_min, d_min, motion, float('nan'),
                            'nothing left to predict' if obstacles else 'no obstacle', [],
                            time.perf_counter() - began)
        times = frame_time + cfg.period * np.arange(1, steps + 1)
        observed_s = np.asarray(observed_s, dtype=float)
        predicted = np.full((len(candidates), steps, 7), np.nan)
        if cfg.tail_prediction == 'rollout':
            future = np.stack([np.concatenate(c.sample(times)[:2], axis=-1)
                               for c in candidates])
            predicted[:] = self.predictor.rollout(observed_s, observed_pv, future)
        else:
            # The plan the running motion was spliced from, moved to where the endpoint is,
            # is rolled out (the motions the predictor knows); going on and every tail are
            # that prediction carried along by their own displacement from it. Stops: rolled.
            root = plan_of(motion)
            p_root, v_root, _ = root.sample(times)
            offset = (np.asarray(motion.sample(np.array([frame_time]))[0]).reshape(3)
                      - np.asarray(root.sample(np.array([frame_time]))[0]).reshape(3))
            stops = [i for i, c in enumerate(candidates) if isinstance(c, StopTail)]
            future = np.stack([np.concatenate([p_root + offset, v_root], axis=-1)]
                              + [np.concatenate(candidates[i].sample(times)[:2], axis=-1)
                                 for i in stops])
            rolled = self.predictor.rollout(observed_s, observed_pv, future)
            for i, c in enumerate(candidates):
                if i not in stops:
                    predicted[i] = rolled[0]
                    predicted[i, :, :3] += c.sample(times)[0] - p_root - offset
            predicted[stops] = rolled[1:]
        first = np.broadcast_to(observed_s[-1], (len(candidates), 1, 7))
        d_min = clearance(np.concatenate([first, predicted], axis=1), obstacles).d_min
        labels = ['continue'] + [c.describe() for c in candidates[1:]]
        alternatives = [(label, float(d)) for label, d in zip(labels, d_min, strict=True)]
        chosen, reason = self._choose(candidates, d_min, labels)
        action = CONTINUE if chosen == 0 else (
            STOP if isinstance(candidates[chosen], StopTail) else REPLAN)
        return Decision(frame_time, action, float(d_min[0]), float(d_min[chosen]),
                        candidates[chosen], float('nan') if chosen == 0 else splice_time,
                        reason, alternatives, time.perf_counter() - began)

    def _choose(self, candidates, d_min, labels) -> tuple:
        """Return the index of the chosen candidate and why (see the module docstring)."""
        margin = self.settings.margin
        mm = [f'{label} {d * 1000:.1f} mm' for label, d in zip(labels, d_min, strict=True)]
        floor = margin - self.settings.tolerance
        if d_min[0] >= floor:
            return 0, (f'predicted d_min {d_min[0] * 1000:.1f} mm >= margin {margin * 1000:.1f} '
                       f'mm - tolerance {self.settings.tolerance * 1000:.1f} mm')
        tails = [i for i, c in enumerate(candidates)
                 if i and isinstance(c, LiftTail | BlendTail)]
        stops = [i for i, c in enumerate(candidates) if isinstance(c, StopTail)]
        best_tail = max(tails, key=lambda i: d_min[i], default=None)
        best_stop = max(stops, key=lambda i: d_min[i], default=None)
        why = (f'predicted d_min below the margin {margin * 1000:.1f} mm - tolerance '
               f'{self.settings.tolerance * 1000:.1f} mm: ' + ', '.join(mm))
        safe = [i for i in tails if d_min[i] >= margin]
        if safe:  # the least extra lift predicted safe: the shortest safe tail
            return min(safe, key=lambda i: candidates[i].lift), why
        # None safe: going on unless it is predicted to touch (stop_below): a tail still
        # predicted inside the margin buys no margin for its detour. Then whichever is
        # predicted clearly better than going on (by min_gain); a stop (the transport
        # abandoned) only when it is predicted not to touch.
        cfg = self.settings
        options = [0]
        if d_min[0] > cfg.stop_below:
            return 0, why
        if best_tail is not None and d_min[best_tail] >= d_min[0] + cfg.min_gain:
            options.append(best_tail)
        if (best_stop is not None and d_min[best_stop] > 0
                and d_min[best_stop] >= d_min[0] + cfg.min_gain):
            options.append(best_stop)
        return max(options, key=lambda i: d_min[i]), why
