"""package.xml names every ROS package the code imports, so rosdep and colcon install them.

Every module of the project (its packages and the launch file) is parsed with `ast`; an
imported top-level name that is a ROS package (in the ament index of this environment) must be
a <depend> or <exec_depend> of package.xml. tf2_ros, absent from the wheels, is checked by its
package's name (tf2_ros_py).
"""

import ast
import pathlib
import xml.etree.ElementTree as ET

from ament_index_python.packages import get_packages_with_prefixes

ROOT = pathlib.Path(__file__).resolve().parent.parent
#: An import name -> the ROS package that provides it, where the two differ.
PROVIDED_BY = {'tf2_ros': 'tf2_ros_py'}


def _imported_names() -> dict:
    """Top-level module names imported anywhere in the project -> a file that imports it."""
    files = [p for d in ROOT.glob('obb_fabric*') if d.is_dir() for p in d.rglob('*.py')]
    files += list((ROOT / 'launch').glob('*.py'))
    names = {}
    for path in files:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                found = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found = [node.module]
            else:
                continue
            for name in found:
                names.setdefault(name.split('.')[0], path.relative_to(ROOT))
    return names


def _declared() -> set:
    root = ET.parse(ROOT / 'package.xml').getroot()
    return {e.text.strip() for tag in ('depend', 'exec_depend') for e in root.iter(tag)}


def test_every_imported_ros_package_is_an_exec_depend():
    ros_packages = set(get_packages_with_prefixes()) | set(PROVIDED_BY)
    imported = {name: where for name, where in _imported_names().items()
                if name in ros_packages and not name.startswith('obb_fabric')
                or name == 'obb_fabric_msgs'}
    assert {'rclpy', 'sensor_msgs', 'tf2_msgs', 'control_msgs'} <= set(imported)  # it looks
    missing = {PROVIDED_BY.get(name, name): str(where) for name, where in imported.items()
               if PROVIDED_BY.get(name, name) not in _declared()}
    assert not missing, f'imported but not in package.xml: {missing}'
