"""The twin as a live cell, advanced tick by tick: what sim_cell_node publishes, without ROS.

A `LiveCell` holds a SimCell and moves its endpoint either along an accepted plan (its
samples, linearly interpolated: `TrajectoryFollower`) or after an in-process fake RC8 (one
controller cycle per tick). Each `tick` advances simulated time by the wall time since the
last tick times `real_time_factor` (at most MAX_STEP), or by exactly one control period with
the fake RC8, and says whether a camera frame is due. SI units, base_link, simulated seconds.
"""

import time
from dataclasses import dataclass

import numpy as np

#: Longest simulated step of one timer tick [s]: beyond it the simulation falls behind.
MAX_STEP = 0.1


class TrajectoryFollower:
    """Endpoint positions of a plan's samples, linearly interpolated in time."""

    def __init__(self, times, positions, start_time: float):
        """Follow samples `times` (T,) [s from the plan's start], `positions` (T, 3) [m]."""
        self.times = np.asarray(times, dtype=float)
        self.positions = np.asarray(positions, dtype=float).reshape(-1, 3)
        self.start_time = start_time

    def position(self, t: float) -> np.ndarray:
        """Commanded endpoint position at simulation time t [m, base_link]."""
        local = t - self.start_time
        return np.array([np.interp(local, self.times, self.positions[:, k]) for k in range(3)])

    def finished(self, t: float) -> bool:
        """Whether the trajectory has ended by time t."""
        return t - self.start_time >= self.times[-1]


@dataclass(frozen=True)
class Tick:
    """One advance of the live cell.

    sim_time, step [s]; the endpoint's commanded position `target` [m] and velocity [m/s]
    (base_link); frame: a camera frame is due.
    """

    sim_time: float
    step: float
    target: np.ndarray
    velocity: np.ndarray
    frame: bool


class LiveCell:
    """A SimCell run in (scaled) real time, its endpoint after a plan or a fake RC8."""

    def __init__(self, cell, period: float, frame_period: float, real_time_factor: float = 1.0,
                 start_tolerance: float = 0.005, gust=None, fake_rc8=None,
                 lockstep_timeout: float = 0.0, clock=time.monotonic):
        """Run `cell` (obb_fabric_sim.cell.SimCell).

        period: endpoint (and fake RC8) period [s]; frame_period: camera period [s];
        start_tolerance: largest distance of a plan's start from the endpoint [m]; gust: a
        disturbances.Gust, timed from when the endpoint first moves; fake_rc8: a FakeRc8 run on
        simulated time (its commanded endpoint moves the cell); lockstep_timeout: longest wall
        time a tick waits for the bridge's next pose (0: no wait) [s]; clock: wall clock [s].
        """
        self.cell, self.period, self.frame_period = cell, period, frame_period
        self.real_time_factor, self.start_tolerance = real_time_factor, start_tolerance
        self.fake_rc8, self.lockstep_timeout, self.clock = fake_rc8, lockstep_timeout, clock
        self.motion_start = None   # simulation time the endpoint first moved [s]
        if gust is not None:
            cell.gust = lambda t: (np.zeros(3) if self.motion_start is None
                                   else gust(t - self.motion_start))
        self.follower = None
        self.sim_time = 0.0
        self.next_frame = 0.0
        self.previous = cell.endpoint.copy()
        self._contact_steps = cell.contact_steps
        self._last_wall = clock()

    def follow(self, times, positions) -> str:
        """Start executing a plan's samples unless it starts away from the endpoint.

        Returns '' when accepted, else why not.
        """
        gap = float(np.linalg.norm(np.asarray(positions[0], dtype=float) - self.cell.endpoint))
        if gap > self.start_tolerance:
            return (f'it starts {gap * 1000:.1f} mm from the endpoint (tolerance '
                    f'{self.start_tolerance * 1000:.1f} mm)')
        self.follower = TrajectoryFollower(times, positions, self.sim_time)
        return ''

    def _target(self) -> np.ndarray:
        if self.fake_rc8 is not None:
            return self.fake_rc8.commanded_endpoint()
        if self.follower is not None:
            target = self.follower.position(self.sim_time)
            if self.follower.finished(self.sim_time):
                self.follower = None
            return target
        return self.cell.endpoint

    def tick(self) -> Tick | None:
        """Advance the twin by one timer tick; None when no time passed.

        A late tick makes a longer step (at most MAX_STEP) rather than slowing simulated time
        down; with the fake RC8, exactly one controller cycle per tick: every commanded pose
        holds for one period of simulated time, however late the tick (the twin then runs
        behind the wall clock). Camera frames missed under load are skipped.
        """
        now = self.clock()
        step = min((now - self._last_wall) * self.real_time_factor, MAX_STEP)
        self._last_wall = now
        if self.fake_rc8 is not None:
            step = self.period
        if step <= 0.0:
            return None
        self.sim_time += step
        if self.fake_rc8 is not None:
            if self.lockstep_timeout > 0.0:
                self.fake_rc8.wait_for_sync_pose(self.lockstep_timeout)
            self.fake_rc8.run_cycle(self.sim_time)
        target = self._target()
        if self.motion_start is None and np.linalg.norm(target - self.previous) > 1e-6:
            self.motion_start = self.sim_time - step
        self.cell.step_to(self.sim_time, target)
        velocity = (target - self.previous) / step
        self.previous = target.copy()
        frame = self.sim_time + 1e-9 >= self.next_frame
        while self.next_frame <= self.sim_time + 1e-9:
            self.next_frame += self.frame_period
        return Tick(self.sim_time, step, target, velocity, frame)

    def touched(self) -> bool:
        """Whether the fabric touched an obstacle since the last call, or touches it now."""
        touched = self.cell.contact_steps > self._contact_steps or self.cell.in_contact()
        self._contact_steps = self.cell.contact_steps
        return bool(touched)
