"""Errors that any layer's command-line verb raises and the CLI reports as one line (no rclpy)."""


class CliError(Exception):
    """An error a verb reports as one line (a bad path, file or argument)."""
