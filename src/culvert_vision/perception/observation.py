"""Moved to :mod:`culvert_vision.core.observation`; this name stays for existing importers."""

from culvert_vision.core.observation import Camera1Frame, Camera2Frame

__all__ = ["Camera1Frame", "Camera2Frame"]
