"""The twin as a live cell (obb_fabric_sim.live_cell), tick by tick, without DDS."""

import numpy as np
import pytest

from obb_fabric.cell_geometry import START
from obb_fabric_sim.cell import SimCell
from obb_fabric_sim.live_cell import MAX_STEP, LiveCell


class FakeClock:
    """A wall clock the test moves [s]."""

    def __init__(self):
        self.now = 100.0

    def __call__(self):
        """Return the time [s]."""
        return self.now


@pytest.fixture()
def live():
    clock = FakeClock()
    cell = SimCell('A', [], seed=0, camera=None, endpoint=START)
    return LiveCell(cell, period=0.008, frame_period=0.075, real_time_factor=0.5,
                    start_tolerance=0.005, gust=lambda t: np.array([t, 0.0, 0.0]),
                    clock=clock), clock


def test_a_tick_advances_by_the_scaled_wall_time_at_most_max_step(live):
    cell, clock = live
    assert cell.tick() is None                    # no wall time passed
    clock.now += 0.016
    tick = cell.tick()
    assert tick.step == pytest.approx(0.008) and tick.sim_time == pytest.approx(0.008)
    assert tick.frame                             # the first frame is due at t = 0
    clock.now += 10.0                             # a very late timer
    tick = cell.tick()
    assert tick.step == pytest.approx(MAX_STEP)
    assert tick.frame and cell.next_frame == pytest.approx(0.15)   # the missed frame skipped
    clock.now += 0.02
    assert not cell.tick().frame


def test_a_plan_is_followed_from_where_the_endpoint_is_and_starts_the_gust_clock(live):
    cell, clock = live
    end = np.asarray(START) + [0.1, 0.0, 0.0]
    assert 'mm from the endpoint' in cell.follow([0.0, 1.0], [np.asarray(START) + 0.01, end])
    assert cell.follow([0.0, 1.0], [START, end]) == ''
    assert np.allclose(cell.cell.gust(5.0), 0.0)  # nothing has moved yet
    positions = []
    for _ in range(30):
        clock.now += 0.2                          # 0.1 s simulated per tick
        tick = cell.tick()
        positions.append(tick.target)
    assert cell.motion_start == pytest.approx(0.0)
    assert positions[4] == pytest.approx(np.asarray(START) + [0.05, 0.0, 0.0])
    assert positions[-1] == pytest.approx(end) and cell.follower is None
    assert cell.cell.gust(2.0)[0] == pytest.approx(2.0)   # timed from the first motion
    assert tick.velocity == pytest.approx(np.zeros(3))
    assert isinstance(cell.touched(), bool)
