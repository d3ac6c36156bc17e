"""The CLI on bad paths, files and arguments.

One line on stderr, a nonzero exit, no traceback (unless --debug); damaged bags are read as far
as they go, with a warning.
"""

import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
BAG = ROOT / 'bags' / 'twin_A_none_s1_0000.mcap'


def _cli(*args, timeout=180):
    return subprocess.run([sys.executable, '-m', 'obb_fabric_app.cli', *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def _one_line_error(out, *words):
    assert out.returncode == 1, out
    lines = [line for line in out.stderr.splitlines() if 'error:' in line]
    assert len(lines) == 1 and 'Traceback' not in out.stderr, out.stderr
    for word in words:
        assert word in lines[0], lines[0]


@pytest.fixture(scope='module')
def truncated(tmp_path_factory):
    path = tmp_path_factory.mktemp('bags') / 'cut.mcap'
    path.write_bytes(BAG.read_bytes()[: BAG.stat().st_size // 2])
    return path


@pytest.fixture(scope='module')
def dataset(tmp_path_factory):
    path = tmp_path_factory.mktemp('data') / 'one.npz'
    out = _cli('dataset', 'build', BAG, '--out', path)
    assert out.returncode == 0, out.stderr
    return path


def test_perceive_a_missing_bag(tmp_path):
    _one_line_error(_cli('perceive', tmp_path / 'nonexistent.mcap'), 'no such bag')


def test_perceive_a_file_that_is_no_bag():
    _one_line_error(_cli('perceive', ROOT / 'README.md'), 'not an MCAP')


def test_debug_shows_the_traceback(tmp_path):
    out = _cli('--debug', 'perceive', tmp_path / 'nonexistent.mcap')
    assert out.returncode != 0 and 'Traceback' in out.stderr


def test_perceive_a_truncated_bag_prints_its_frames_and_warns(truncated):
    out = _cli('perceive', truncated)
    assert out.returncode == 0, out.stderr
    assert sum('center' in line for line in out.stdout.splitlines()) >= 5
    warnings = [line for line in out.stderr.splitlines() if 'damaged or truncated' in line]
    assert len(warnings) == 1 and 'bytes' in warnings[0] and 'messages' in warnings[0]


def test_obstacles_on_a_truncated_bag_warns(truncated):
    out = _cli('obstacles', truncated)
    assert out.returncode == 0 and 'obstacle(s)' in out.stdout
    assert 'damaged or truncated' in out.stderr


def test_dataset_build_on_a_truncated_bag_warns(truncated, tmp_path):
    out = _cli('dataset', 'build', truncated, '--out', tmp_path / 'd.npz')
    assert out.returncode == 0 and 'damaged or truncated' in out.stderr


def test_bag_info_on_a_truncated_bag_exits_1(truncated):
    out = _cli('bag-info', truncated)
    assert out.returncode == 1 and '/camera/points' in out.stdout
    assert 'damaged or truncated' in out.stderr


def test_train_with_missing_data(tmp_path):
    _one_line_error(_cli('train', '--model', 'lstm', '--data', tmp_path / 'no.npz',
                         '--out', tmp_path / 'm.pt'), 'no such file')


def test_train_with_wrong_data(tmp_path):
    _one_line_error(_cli('train', '--model', 'lstm', '--data', BAG, '--out', tmp_path / 'm.pt'),
                    'not a dataset')


def test_evaluate_a_model_that_is_no_checkpoint(dataset):
    _one_line_error(_cli('evaluate', '--model', ROOT / 'README.md', '--data', dataset,
                         '--split', 'train'), '--model', 'checkpoint')


def test_evaluate_on_an_empty_split(dataset):
    _one_line_error(_cli('evaluate', '--model', 'rigid', '--data', dataset, '--split', 'test'),
                    'test split is empty')


def test_train_out_into_a_missing_folder_creates_it(dataset, tmp_path):
    out_path = tmp_path / 'new' / 'deeper' / 'm.pt'
    out = _cli('train', '--model', 'lstm', '--lstm-hidden', '8', '--epochs', '1', '--threads',
               '1', '--data', dataset, '--out', out_path)
    assert out.returncode == 0, out.stderr
    assert out_path.is_file() and f'created folder {out_path.parent}' in out.stderr
