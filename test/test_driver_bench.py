"""`obb-fabric bench driver` runs end to end (a short run: the real one streams 10 s)."""

from obb_fabric.cli import main


def test_bench_driver_prints_both_pacings_and_the_ratio(capsys):
    assert main(['bench', 'driver', '--seconds', '1.2', '--baseline-seconds', '1.2']) == 0
    out = capsys.readouterr().out
    assert 'deadline  poses   154' in out and 'sleep  poses   154' in out
    assert 'baseline / deadline: |period-8| p99 x' in out and 'phase p99' in out
    assert 'no missed cycle:' in out


def test_bench_driver_reports_a_stream_it_could_not_run(capsys):
    assert main(['bench', 'driver', '--seconds', '0.3', '--baseline-seconds', '0.3']) == 1
    assert 'rejected before any motion' in capsys.readouterr().out
