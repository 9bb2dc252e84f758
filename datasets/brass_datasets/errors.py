"""The errors of brass_datasets, all Brass errors so that they cross the wire as such.

    brass.ValidationError (422)
    ├── MeshFolderError        a mesh folder that cannot be read, or a mesh with no inside
    ├── ProtocolError          a task protocol that is incomplete or malformed
    └── BenchmarkError         a benchmark dataset, spec, metric or result that is invalid
    brass.BrassError (500)
    └── ToolMissing            a program or library a check needs is not installed
"""

from __future__ import annotations

from brass import BrassError, ValidationError


class MeshFolderError(ValidationError):
    code = "mesh_folder"


class ProtocolError(ValidationError):
    code = "protocol"


class BenchmarkError(ValidationError):
    code = "benchmark"


class ToolMissing(BrassError):
    code = "tool_missing"
