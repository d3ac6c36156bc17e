"""obb_fabric: the foundation of every package: state, cell geometry, clouds, bags, QoS."""

__version__ = '0.1.0'
