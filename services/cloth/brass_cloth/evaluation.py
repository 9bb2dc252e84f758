"""What the benchmarks of section 3.3 need besides the services: the seven-article test set
(one short-sleeve shirt, one long-sleeve shirt, pants, a skirt, a towel and two infant
garments, as in Figure 3.8; the dimensions are ours), separate training articles for
fitting the HMM's parameters, and the scoring rule "within 5 cm of the points on the cloth
that the robot is actually holding".

Scoring is modulo the article's symmetries: a two-layer garment whose outline is mirror-
symmetric looks the same turned around (mirror across u and swap the layers), so no
silhouette can tell those grasp states apart; they count as the same grasp.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

from .article import ArticleSpec, build_article, scaled_spec
from .library import ArticleRecord, fast_solver, precompute, read_article, write_library
from .mesh import ClothMesh
from .outlines import ClothingType
from .params import HmmParameters

TEST_SET = (
    ArticleSpec("t_shirt", ClothingType.T_SHIRT, (0.46, 0.62, 0.20)),
    ArticleSpec("long_sleeve_shirt", ClothingType.LONG_SLEEVE_SHIRT, (0.48, 0.68, 0.58)),
    ArticleSpec("pants", ClothingType.PANTS, (0.40, 1.00, 0.76)),
    ArticleSpec("skirt", ClothingType.SKIRT, (0.36, 0.52, 0.62)),
    ArticleSpec("towel", ClothingType.TOWEL, (0.50, 0.90, 0.04)),
    ArticleSpec("infant_bodysuit", ClothingType.INFANT_BODYSUIT, (0.22, 0.34, 0.07)),
    ArticleSpec("infant_dress", ClothingType.INFANT_DRESS, (0.24, 0.40, 0.40)),
)

TRAINING_SET = (
    ArticleSpec("train_shirt", ClothingType.T_SHIRT, (0.40, 0.56, 0.16)),
    ArticleSpec("train_pants", ClothingType.PANTS, (0.34, 0.86, 0.64)),
    ArticleSpec("train_towel", ClothingType.TOWEL, (0.40, 0.60, 0.05)),
)

#: Experiment 2's size variants: ±10 cm in the first or the second dimension.
SIZE_STEPS = ((0, 0.10), (0, -0.10), (1, 0.10), (1, -0.10))


def size_variants(spec: ArticleSpec) -> list[ArticleSpec]:
    sign = {1: "+", -1: "-"}
    return [scaled_spec(spec, dim, delta, f"{spec.name}_d{dim}{sign[int(np.sign(delta))]}10")
            for dim, delta in SIZE_STEPS]


def library_root(specs: list[ArticleSpec], params: HmmParameters, cache: Path) -> Path:
    """Where ``build_or_load`` keeps the article dataset of these specs and parameters."""
    key = hashlib.sha256(json.dumps([[asdict(s) for s in specs], asdict(params)],
                                    default=str).encode()).hexdigest()[:16]
    return Path(cache) / key


def build_or_load(specs: list[ArticleSpec], params: HmmParameters,
                  cache: Path) -> list[ArticleRecord]:
    """Article records, from ``cache`` when built before with the same specs and
    parameters (building one takes a few seconds: geodesics and ~400 simulations); the
    folder ``library_root`` names is an article dataset a service can map."""
    root = library_root(specs, params, cache)
    if (root / "complete").is_file():
        return [read_article(root, s.name) for s in specs]
    records = []
    for spec in specs:
        article = build_article(spec)
        records.append(precompute(article, fast_solver(article), params))
    write_library(root, records, params)
    (root / "complete").write_text("ok")
    return records


def _layers(mesh: ClothMesh) -> tuple[int, int]:
    rim = int(mesh.rim.sum())
    interior = (mesh.n_vertices - rim) // 2
    return rim, rim + interior


def _candidates(mesh: ClothMesh, back: bool) -> np.ndarray:
    rim, planar = _layers(mesh)
    layer = np.arange(planar, mesh.n_vertices) if back else np.arange(rim, planar)
    return np.concatenate([np.arange(rim), layer])


def _is_back(mesh: ClothMesh) -> np.ndarray:
    _, planar = _layers(mesh)
    return np.arange(mesh.n_vertices) >= planar


def symmetry_maps(mesh: ClothMesh, tolerance: float = 0.01) -> list[np.ndarray]:
    """Vertex maps of the rigid symmetries of a two-layer article (identity first). A
    symmetry counts when the outline (the rim vertices) maps onto itself within
    ``tolerance``; inner vertices, which the mesher places asymmetrically, map to the
    nearest vertex of the right layer."""
    p = mesh.vertices[:, :2]
    v_mid = 0.5 * (p[:, 1].min() + p[:, 1].max())
    back = _is_back(mesh)
    maps = [np.arange(mesh.n_vertices)]
    for mirror_u, mirror_v in ((True, False), (False, True), (True, True)):
        swap = mirror_u != mirror_v   # a mirror in the plane is a turn only with the layers
        q = p.copy()
        if mirror_u:
            q[:, 0] = -q[:, 0]
        if mirror_v:
            q[:, 1] = 2 * v_mid - q[:, 1]
        mapping = np.empty(mesh.n_vertices, dtype=int)
        error = np.empty(mesh.n_vertices)
        for target_back in (False, True):
            rows = np.flatnonzero(back == (target_back != swap))
            cand = _candidates(mesh, target_back)
            d = np.linalg.norm(q[rows, None, :] - p[None, cand, :], axis=2)
            mapping[rows] = cand[d.argmin(axis=1)]
            error[rows] = d.min(axis=1)
        rim = error[mesh.rim]
        if np.median(rim) < tolerance and rim.max() < 5 * tolerance:
            maps.append(mapping)
    return maps


def transfer_vertex(source: ArticleRecord, target: ArticleRecord, vertex: int) -> int:
    """The target-article vertex at the same place, in bounding-box coordinates and on the
    same layer, as ``vertex`` of a source article (a size variant of it)."""
    def normalised(record: ArticleRecord) -> np.ndarray:
        p = record.mesh.vertices[:, :2]
        lo, hi = p.min(axis=0), p.max(axis=0)
        return np.asarray((p - lo) / (hi - lo))

    back = bool(_is_back(source.mesh)[vertex])
    cand = _candidates(target.mesh, back)
    d = np.linalg.norm(normalised(target)[cand] - normalised(source)[vertex], axis=1)
    return int(cand[d.argmin()])


def grasp_within(predicted: tuple[int, int], actual: tuple[int, int], record: ArticleRecord,
                 maps: list[np.ndarray], radius: float = 0.05) -> bool:
    """Both predicted vertices within ``radius`` (geodesic) of the held ones, up to the
    article's symmetries."""
    geo = record.geodesics
    return any(geo[m[predicted[0]], actual[0]] <= radius
               and geo[m[predicted[1]], actual[1]] <= radius for m in maps)
