"""obb_fabric_app: the application layer: bring-up, the main job, trials, calibration, the CLI.

It may import every package below it (docs/architecture.md, "Layers"); nothing imports it but
the launch file and the tests.
"""
