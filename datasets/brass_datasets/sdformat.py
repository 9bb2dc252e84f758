"""SDFormat (Gazebo's model format) for one object, and a check with the real parser.

The check runs ``cmdCheck`` of Debian's ``libsdformat12`` (the function behind
``ign sdf -k``: parse, validate against the specification, check frames and names) in a
child process, so that the parser's messages, which it prints, can be read back and a
crash of the library cannot take the caller down.
"""

from __future__ import annotations

import ctypes.util
import subprocess
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from .errors import ToolMissing
from .object_model import ObjectModel, numbers, xml_text

SDFORMAT_VERSION = "1.7"
LIBRARY_NAMES = ("sdformat12", "sdformat13", "sdformat14")
_CHECK = ("import ctypes, sys\n"
          "lib = ctypes.CDLL(sys.argv[1])\n"
          "lib.cmdCheck.argtypes = [ctypes.c_char_p]\n"
          "sys.exit(0 if lib.cmdCheck(sys.argv[2].encode()) == 0 else 1)\n")


def _geometry(parent: ET.Element, tag: str, uri: str) -> None:
    element = ET.SubElement(parent, tag, name=tag)
    mesh = ET.SubElement(ET.SubElement(element, "geometry"), "mesh")
    ET.SubElement(mesh, "uri").text = uri


def sdformat_xml(model: ObjectModel) -> str:
    sdf = ET.Element("sdf", version=SDFORMAT_VERSION)
    link = ET.SubElement(ET.SubElement(sdf, "model", name=model.name), "link", name="link")
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(inertial, "pose").text = numbers(*model.mass.center_of_mass, 0, 0, 0)
    ET.SubElement(inertial, "mass").text = numbers(model.mass.mass_kg)
    inertia = ET.SubElement(inertial, "inertia")
    for key, value in model.mass.urdf_terms().items():
        ET.SubElement(inertia, key).text = numbers(value)
    _geometry(link, "collision", model.collision_mesh)
    _geometry(link, "visual", model.visual_mesh)
    return xml_text(sdf)


@dataclass(frozen=True)
class SdformatCheck:
    valid: bool
    parser: str         # the library that checked it
    messages: str       # what the parser printed


def sdformat_library() -> str | None:
    """The path or soname of an installed libsdformat, or None."""
    for name in LIBRARY_NAMES:
        found = ctypes.util.find_library(name)
        if found:
            return found
    return None


def check_sdformat(path: Path, timeout_s: float = 60.0) -> SdformatCheck:
    """Parse and validate ``path`` with libsdformat (Debian's ``libsdformat12-12``)."""
    library = sdformat_library()
    if library is None:
        raise ToolMissing("no libsdformat is installed: apt-get install "
                                "libsdformat12-12")
    done = subprocess.run([sys.executable, "-c", _CHECK, library, str(Path(path).resolve())],
                          capture_output=True, text=True, timeout=timeout_s)
    return SdformatCheck(done.returncode == 0, library, (done.stdout + done.stderr).strip())
