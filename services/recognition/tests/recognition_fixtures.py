"""Helpers shared by the recognition tests (a module of its own: ``conftest`` is a name
every test folder uses)."""

from __future__ import annotations

from typing import Any

from brass_recognition.scenes_objects import OBJECTS_ROOT as OBJECTS

import brass

__all__ = ["LABELS", "OBJECTS", "scene_cloud"]

LABELS = ("shampoo", "stapler_1", "poker_1")


def scene_cloud(scene: Any, **overrides: Any) -> brass.PointCloud:
    k = scene.intrinsics
    xyz = overrides.pop("xyz", scene.points)
    fields = {"rgb": scene.rgb, "gravity": scene.gravity,
              "intrinsics": brass.CameraIntrinsics(width=k.width, height=k.height, fx=k.fx,
                                                   fy=k.fy, cx=k.cx, cy=k.cy)}
    fields.update(overrides)
    return brass.PointCloud(xyz, **fields)
