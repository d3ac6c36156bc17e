"""Endpoint states matched to capture stamps: interpolation, extrapolation, order."""

import numpy as np

from obb_fabric_perception.endpoint_buffer import EndpointBuffer, WaitingClouds


def test_interpolates_between_states_and_extrapolates_a_little():
    buffer = EndpointBuffer(horizon=1.0, tolerance=0.05)
    assert buffer.at(0.0) is None
    buffer.add(10.0, (0.0, 0.45, -1.0), (-0.8, 0.0, 0.0))
    buffer.add(10.1, (-0.08, 0.45, -1.0), (-0.8, 0.0, 0.0))
    np.testing.assert_allclose(buffer.at(10.025), [-0.02, 0.45, -1.0])
    np.testing.assert_allclose(buffer.at(10.1), [-0.08, 0.45, -1.0])
    # Past the newest state: extrapolated with its velocity, within the tolerance only.
    np.testing.assert_allclose(buffer.at(10.14), [-0.112, 0.45, -1.0])
    assert buffer.at(10.2) is None
    assert buffer.at(9.9) is None


def test_out_of_order_states_and_horizon():
    buffer = EndpointBuffer(horizon=0.5, tolerance=0.0)
    for t in (0.0, 0.2, 0.1, 0.4, 0.3):
        buffer.add(t, (t, 0.0, 0.0))
    np.testing.assert_allclose(buffer.at(0.15), [0.15, 0.0, 0.0])
    buffer.add(0.8, (0.8, 0.0, 0.0))
    assert len(buffer) == 3          # 0.3, 0.4, 0.8 are within 0.5 s of the newest
    assert buffer.at(0.2) is None


def test_a_jump_back_in_time_clears_the_history():
    buffer = EndpointBuffer(horizon=2.0)
    for k in range(30):
        buffer.add(0.1 * k, (0.1 * k, 0.0, 0.0))
    buffer.add(0.0, (5.0, 0.0, 0.0))        # the bag started again from its beginning
    assert len(buffer) == 1
    np.testing.assert_allclose(buffer.at(0.0), (5.0, 0.0, 0.0))


def test_clouds_wait_for_their_endpoint_state_at_most_the_wait_and_the_capacity():
    waiting = WaitingClouds(wait=0.05, capacity=2)
    assert waiting.must_wait(10.0, newest=9.99)
    assert not waiting.must_wait(10.0, newest=10.0) and not waiting.must_wait(10.0, None)
    assert not WaitingClouds(0.0, 2).must_wait(10.0, newest=9.0)   # wait 0: never
    assert waiting.add('a', 10.00, now=1.00) == []
    assert waiting.add('b', 10.08, now=1.08) == []
    assert waiting.add('c', 10.16, now=1.16) == ['a']            # full: the oldest goes
    assert waiting.reached(10.10) == ['b'] and len(waiting) == 1
    assert waiting.expired(now=1.20) == []
    assert waiting.expired(now=1.21) == ['c'] and len(waiting) == 0
