"""What every simulator format says about one rigid object: its name, mass properties and
the visual and collision meshes (paths relative to the model file)."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

from .inertia import MassProperties


@dataclass(frozen=True)
class ObjectModel:
    name: str
    mass: MassProperties
    visual_mesh: str        # e.g. "meshes/textured.obj"
    collision_mesh: str     # e.g. "meshes/collision.obj"


def numbers(*values: float) -> str:
    """Space-separated, with enough digits that a parser reads back the same doubles."""
    return " ".join(f"{v + 0.0:.17g}" for v in values)  # + 0.0: no "-0"


def xml_text(root: ET.Element) -> str:
    ET.indent(root)
    return ET.tostring(root, encoding="unicode", xml_declaration=True) + "\n"
