"""`obb-fabric bench driver` runs end to end (short runs: the real one streams 3 x 10 s)."""

from obb_fabric_app.cli import main


def test_bench_driver_reports_every_row_with_its_aborted_streams(capsys):
    assert main(['bench', 'driver', '--seconds', '1.2', '--baseline-seconds', '1.2',
                 '--streams', '1']) == 0
    out = capsys.readouterr().out
    assert 'default strict fake_rc8' in out
    for row in ('deadline     sync  streams   1  aborted', 'deadline buffered  streams   1',
                'sleep     sync  streams   1  aborted'):
        assert row in out
    assert 'baseline / deadline (sync): |period-8| p99 x' in out
    assert 'no abort:' in out and 'no missed cycle:' in out


def test_bench_driver_reports_a_stream_it_could_not_run(capsys):
    assert main(['bench', 'driver', '--seconds', '0.3', '--baseline-seconds', '0.3']) == 1
    assert 'rejected before any motion' in capsys.readouterr().out


def test_bench_driver_soak_and_fuzz_options(capsys):
    assert main(['bench', 'driver', '--seconds', '1.2', '--soak', '1']) == 0
    assert 'soak 1 s' in capsys.readouterr().out
    assert main(['bench', 'driver', '--fuzz', '300']) == 0
    assert 'no crash and no stall: yes' in capsys.readouterr().out


def test_bench_driver_wakeup_probe_reports_the_machines_lateness(capsys):
    assert main(['bench', 'driver', '--wakeup', '0.2']) == 0
    out = capsys.readouterr().out
    assert 'wakeup lateness, normal priority, 2 ms deadlines for 0.2 s' in out
    assert 'later than one 8 ms cycle:' in out
