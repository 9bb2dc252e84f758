"""Brass benchmarks: the YCB object set (Table 5.1 of the source), simulator models from
object meshes, task protocols (Section 5.4), the benchmark runner and leaderboards.

Model export lives in ``brass_datasets.models`` (the ``models`` extra: trimesh, Open3D) and
the leaderboard routes in ``brass_datasets.leaderboard_api`` (mounted by ``brass up``);
neither is imported here, so a client needs neither.
"""

from .benchmark import BenchmarkSpec, MetricKind, MetricSpec, ValueOf
from .errors import BenchmarkError, MeshFolderError, ProtocolError, ToolMissing
from .leaderboard import Leaderboard, LeaderboardEntry, build_leaderboard
from .protocol import TaskProtocol, bundled_protocols, find_protocol, parse_protocol
from .results import CaseOutcome, ProtocolResult, ServiceResult, StoredResult
from .runner import BenchmarkRunner, RunOptions, RunReport, submit_result
from .ycb import YcbCategory, YcbObject, by_category, ycb_objects
from .ycb import find as find_ycb_object

__all__ = [
    "BenchmarkError",
    "BenchmarkRunner",
    "BenchmarkSpec",
    "CaseOutcome",
    "Leaderboard",
    "LeaderboardEntry",
    "MeshFolderError",
    "MetricKind",
    "MetricSpec",
    "ProtocolError",
    "ProtocolResult",
    "RunOptions",
    "RunReport",
    "ServiceResult",
    "StoredResult",
    "TaskProtocol",
    "ToolMissing",
    "ValueOf",
    "YcbCategory",
    "YcbObject",
    "build_leaderboard",
    "bundled_protocols",
    "by_category",
    "find_protocol",
    "find_ycb_object",
    "parse_protocol",
    "submit_result",
    "ycb_objects",
]
