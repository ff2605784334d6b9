"""The camera moved to :mod:`scenegrasp.geometry.camera`; these names stay importable here."""

from scenegrasp.geometry.camera import Camera, Intrinsics, look_at_pose, orbit_camera

__all__ = ["Camera", "Intrinsics", "look_at_pose", "orbit_camera"]
