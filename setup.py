"""ament_python package obb_fabric: the foundation, the algorithm packages, the twin and the app."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'obb_fabric'

# One console script per node of the node graph (docs/architecture.md), plus the user CLI.
NODES = {
    'fabric_perception': 'obb_fabric_perception.fabric_perception_node:main',
    'obstacle_detector': 'obb_fabric_perception.obstacle_detector_node:main',
    'fabric_predictor': 'obb_fabric_predictor.fabric_predictor_node:main',
    'transport_planner': 'obb_fabric_planner.transport_planner_node:main',
    'motion_monitor': 'obb_fabric_planner.motion_monitor_node:main',
    'denso_bridge': 'obb_fabric_driver.denso_bridge_node:main',
    'fake_rc8': 'obb_fabric_driver.fake_rc8:main',
    'sim_cell': 'obb_fabric_sim.sim_cell_node:main',
    'bag_player': 'obb_fabric.bag_player_node:main',
    'bag_recorder': 'obb_fabric.bag_recorder_node:main',
    'endpoint_adapter': 'obb_fabric.endpoint_adapter_node:main',
}

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(include=['obb_fabric*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/launch', glob('launch/*.py')),
        ('share/' + PACKAGE + '/config', glob('config/*.yaml') + glob('config/*.xml')),
        ('share/' + PACKAGE + '/config/scenarios', glob('config/scenarios/*.yaml')),
        ('share/' + PACKAGE + '/models', glob('models/*')),
        ('share/' + PACKAGE + '/bags', glob('bags/*.mcap') + glob('bags/*.md')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='obb_fabric developers',
    maintainer_email='obb-fabric@example.com',
    description='Collision-free robotic transport of hanging fabric with OBB-Transformer.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [f'{name} = {target}' for name, target in NODES.items()]
        + ['obb-fabric = obb_fabric_app.cli:main'],
    },
)
