"""OpenRAVE KinBody XML for one object (Section 5.3 of the source: "we link to the display
and collision meshes from a KinBody XML file"): one dynamic body whose ``trimesh`` geometry
collides with ``<Data>`` and renders ``<Render>``, and a custom mass."""

from __future__ import annotations

import xml.etree.ElementTree as ET

from .object_model import ObjectModel, numbers, xml_text


def kinbody_xml(model: ObjectModel) -> str:
    kinbody = ET.Element("KinBody", name=model.name)
    body = ET.SubElement(kinbody, "Body", name=model.name, type="dynamic")
    geom = ET.SubElement(body, "Geom", type="trimesh")
    ET.SubElement(geom, "Data").text = f"{model.collision_mesh} 1.0"
    ET.SubElement(geom, "Render").text = f"{model.visual_mesh} 1.0"
    mass = ET.SubElement(body, "Mass", type="custom")
    ET.SubElement(mass, "total").text = numbers(model.mass.mass_kg)
    ET.SubElement(mass, "com").text = numbers(*model.mass.center_of_mass)
    ET.SubElement(mass, "inertia").text = numbers(*model.mass.inertia_matrix.ravel())
    return xml_text(kinbody)
