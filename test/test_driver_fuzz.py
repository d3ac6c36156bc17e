"""10,000 fuzzed inputs against the codec and 10,000 against the fake RC8's server.

Random bytes, mutated valid requests and lengths at the limits (obb_fabric_driver.fuzz), over
real UDP and TCP sockets: no exception but ProtocolError from the codec, no crash in the
server, every input answered or its connection closed within 1.5 s (no stall), and a valid
client served afterwards. A longer run: `obb-fabric bench driver --fuzz N`.
"""

import logging
import threading

import numpy as np
import pytest

from obb_fabric_driver.bcap_client import BcapClient
from obb_fabric_driver.fake_rc8 import FakeRc8
from obb_fabric_driver.fuzz import fuzz_codec, fuzz_packets, fuzz_server


class _Errors(logging.Handler):
    def __init__(self):
        super().__init__(logging.ERROR)
        self.records = []

    def emit(self, record):
        self.records.append(record)


@pytest.fixture()
def crashes(monkeypatch):
    """Exceptions that escaped a thread, and errors the fake logged."""
    found = []
    monkeypatch.setattr(threading, 'excepthook', lambda args: found.append(args.exc_value))
    handler = _Errors()
    logging.getLogger('obb_fabric_driver').addHandler(handler)
    yield found, handler.records
    logging.getLogger('obb_fabric_driver').removeHandler(handler)


def test_the_codec_only_ever_raises_protocol_errors():
    packets = fuzz_packets(np.random.default_rng(16), 10_000)
    counts = fuzz_codec(packets)
    assert counts['crashes'] == 0
    assert counts['decoded'] > 100 and counts['rejected'] > 5000  # both paths exercised


def test_the_server_answers_or_closes_every_fuzzed_input_and_serves_on(crashes):
    thread_errors, logged = crashes
    rng = np.random.default_rng(1616)  # a seed of its own, apart from the codec test's
    with FakeRc8(port=0, max_empty_cycles=10, frame_timeout_s=0.02) as fake:
        udp = fuzz_server(fake.port, fuzz_packets(rng, 9_000), 'udp')
        tcp = fuzz_server(fake.port, fuzz_packets(rng, 1_000), 'tcp')
        for counts in (udp, tcp):
            assert counts['stalls'] == 0, counts
            assert counts['sent'] + counts['skipped'] == (9_000 if counts is udp else 1_000)
        assert udp['replies'] > 8_000 and tcp['closed'] > 300
        assert fake.malformed > 1000
        with BcapClient(f'tcp:127.0.0.1:{fake.port}', timeout_s=1.0) as client:
            robot = client.controller_get_robot(client.controller_connect())
            assert client.read_variable(robot, '@TYPE_NAME') == 'VS-087'
        with BcapClient(f'udp:127.0.0.1:{fake.port}', timeout_s=1.0) as client:
            robot = client.controller_get_robot(client.controller_connect())
            assert client.read_variable(robot, '@TYPE_NAME') == 'VS-087'
    assert thread_errors == []
    assert [r.getMessage() for r in logged] == []
