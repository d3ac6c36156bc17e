"""The perception YAML files hold only declared parameters, at their defaults.

The cell geometry (camera pose, clamp tool, attachment) is left out of them on purpose: its
defaults come from obb_fabric.cell_geometry, the one source the twin and planner share.
"""

import pytest
import yaml

from obb_fabric.paths import config_dir
from obb_fabric_perception import fabric_perception_node, obstacle_detector_node
from obb_fabric_perception.parameter_specs import CAMERA_SPECS, fabric_specs, obstacle_specs

NODES = {
    'fabric_perception': {**CAMERA_SPECS, **fabric_perception_node.NODE_SPECS, **fabric_specs()},
    'obstacle_detector': {**CAMERA_SPECS, **obstacle_detector_node.NODE_SPECS,
                          **obstacle_specs()},
}


GEOMETRY = {'camera_position', 'camera_quaternion', 'attach_offset', 'clamp_offset', 'clamp_size'}


@pytest.mark.parametrize('node', sorted(NODES))
def test_yaml_matches_the_declared_parameters(node):
    values = yaml.safe_load((config_dir() / f'{node}.yaml').read_text())[node]['ros__parameters']
    specs = NODES[node]
    assert set(values) == set(specs) - GEOMETRY
    for name, (default, description) in specs.items():
        assert description
        if name not in GEOMETRY:
            assert values[name] == pytest.approx(default), name
