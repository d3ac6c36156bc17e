"""Rewrite the build-machine paths in the ROS 2 wheels' exported CMake files.

The Jazzy wheels export `/opt/python/cp311-cp311/include/python3.11` and that interpreter's
NumPy include directory; a rosidl build in this venv needs its own. Idempotent.
Usage: python patch_cmake_exports.py VENV
"""

import pathlib
import re
import sys
import sysconfig

import numpy

BUILD_PREFIX = re.compile(r'/opt/python/cp311-cp311/include/python3\.11')
BUILD_NUMPY = re.compile(
    r'/opt/python/cp311-cp311/lib/python3\.11/site-packages/numpy/_core/include')


def main(venv: str) -> int:
    """Patch every *.cmake under VENV/share; print how many files changed."""
    python_include = sysconfig.get_paths()['include']
    numpy_include = numpy.get_include()
    changed = 0
    for path in pathlib.Path(venv, 'share').rglob('*.cmake'):
        text = path.read_text(errors='surrogateescape')
        new = BUILD_NUMPY.sub(numpy_include, BUILD_PREFIX.sub(python_include, text))
        if new != text:
            path.write_text(new, errors='surrogateescape')
            changed += 1
    print(f'patched {changed} CMake files')
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1]))
