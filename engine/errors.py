"""Provides the engine's error types."""


class SceneError(ValueError):
    """A scene, material or file that cannot be simulated; the message names the problem and where."""
