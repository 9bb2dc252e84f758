"""URDF for one object (Section 5.3 of the source): one link with the table's mass, the
mesh's inertia about its centre of mass, and the visual and collision meshes."""

from __future__ import annotations

import xml.etree.ElementTree as ET

from .object_model import ObjectModel, numbers, xml_text


def _mesh(parent: ET.Element, tag: str, filename: str) -> None:
    element = ET.SubElement(parent, tag)
    ET.SubElement(element, "origin", xyz="0 0 0", rpy="0 0 0")
    geometry = ET.SubElement(element, "geometry")
    ET.SubElement(geometry, "mesh", filename=filename, scale="1 1 1")


def urdf_xml(model: ObjectModel) -> str:
    robot = ET.Element("robot", name=model.name)
    link = ET.SubElement(robot, "link", name=model.name)
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(inertial, "origin", xyz=numbers(*model.mass.center_of_mass), rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=numbers(model.mass.mass_kg))
    ET.SubElement(inertial, "inertia", {k: numbers(v)
                                        for k, v in model.mass.urdf_terms().items()})
    _mesh(link, "visual", model.visual_mesh)
    _mesh(link, "collision", model.collision_mesh)
    return xml_text(robot)
