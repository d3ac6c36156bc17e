"""Where the package's shared data lives, from the source tree or from an install."""

import os
import pathlib
import sys

_SOURCE_ROOT = pathlib.Path(__file__).resolve().parent.parent


def share_dir() -> pathlib.Path:
    """Return the package's data root: the source tree if present, else share/obb_fabric."""
    if (_SOURCE_ROOT / 'config').is_dir() and (_SOURCE_ROOT / 'package.xml').is_file():
        return _SOURCE_ROOT
    os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    from ament_index_python.packages import get_package_share_directory  # an install only
    return pathlib.Path(get_package_share_directory('obb_fabric'))


def config_dir() -> pathlib.Path:
    """Return the folder of the parameter YAML files."""
    return share_dir() / 'config'


def models_dir() -> pathlib.Path:
    """Return the folder of the shipped model checkpoints."""
    return share_dir() / 'models'


def bags_dir() -> pathlib.Path:
    """Return the folder of the shipped MCAP bags."""
    return share_dir() / 'bags'


def launch_dir() -> pathlib.Path:
    """Return the folder of the launch files."""
    return share_dir() / 'launch'
