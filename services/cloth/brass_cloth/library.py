"""The article dataset: candidate article meshes and their precomputed simulations, the data
resource both cloth services read (DESIGN.md: "Candidate article meshes and precomputed
simulations are a data resource (a dataset), not service state").

Layout (one folder per article under ``articles/``)::

    params.json                      HMM parameters (``HmmParameters``)
    articles/<name>/article.json     type, dimensions, landmarks, desired configurations
    articles/<name>/mesh.npz         rest vertices, faces, rim flags, geodesic distances
    articles/<name>/heights.npy      d_ij: depth of v_j below v_i when held by v_i alone
    articles/<name>/pairs.npz        two-point simulations of the pairs reachable from
                                     lowest-point grasps (section 3.3.1's subset of pairs)

Held by one point the simulator's optimum is a vertical line (section 3.2.3), so a
one-point simulation is fully described by its row of ``heights``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .admm_solver import FastSolver
from .article import Article, ArticleSpec
from .errors import ClothInputError, SimulationDidNotConverge
from .mesh import ClothMesh, check_manifold
from .outlines import parse_clothing_type
from .params import HmmParameters
from .simulation import ClothSolver, make_grasp
from .strain import SIGMA, strain_operator
from .transitions import lowest_point_transitions


@dataclass(frozen=True)
class PairSimulations:
    """Cached two-point simulations: pair k holds (left, right) = pairs[k], grippers
    separations[k] apart, configuration positions[k] (N×3)."""

    pairs: np.ndarray
    separations: np.ndarray
    positions: np.ndarray

    def find(self, left: int, right: int) -> int | None:
        hits = np.flatnonzero((self.pairs[:, 0] == left) & (self.pairs[:, 1] == right))
        return int(hits[0]) if len(hits) else None


@dataclass(frozen=True)
class ArticleRecord:
    spec: ArticleSpec
    mesh: ClothMesh
    landmarks: dict[str, int]
    configurations: dict[str, tuple[int, int]]
    default_configuration: str
    geodesics: np.ndarray = field(repr=False)
    heights: np.ndarray = field(repr=False)
    pairs: PairSimulations = field(repr=False)

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def hang_lengths(self) -> np.ndarray:
        """h_sim for each held vertex: the length of the simulated vertical line."""
        return np.asarray(self.heights.max(axis=1))


def gripper_positions(separation: float) -> np.ndarray:
    """Left gripper at u = +s/2, right at −s/2, both at height 0 (the source's x_l, x_r)."""
    return np.array([[0.0, separation / 2, 0.0], [0.0, -separation / 2, 0.0]])


def one_point_heights(article: Article, solver: ClothSolver) -> np.ndarray:
    """d_ij for every held vertex i, from the simulator held at v_i alone."""
    n = article.mesh.n_vertices
    heights = np.empty((n, n))
    for i in range(n):
        result = solver.solve(make_grasp([i], np.zeros((1, 3)), n))
        heights[i] = np.maximum(-result.positions[:, 2], 0.0)
    return heights


def reachable_pairs(heights: np.ndarray, geodesics: np.ndarray, params: HmmParameters,
                    transfers: int = 2, max_pairs: int = 60,
                    min_probability: float = 1e-4) -> list[tuple[int, int]]:
    """(held, lowest) pairs a lowest-point sequence ends in: the most probable pairs after
    ``transfers`` regrasps from a uniformly random pick-up (at most ``max_pairs``), keeping
    only pairs the grippers' separation does not tear apart (σ·geodesic > separation)."""
    T = lowest_point_transitions(heights, params.lam)
    held = np.full(len(T), 1.0 / len(T))
    for _ in range(transfers):
        held = held @ T
    joint = held[:, None] * T
    hang = heights.max(axis=1)
    feasible = SIGMA * geodesics > 1.01 * params.separation_ratio * hang[:, None]
    joint = np.where(feasible, joint, 0.0)
    order = np.argsort(-joint, axis=None)[:max_pairs]
    return [(int(i), int(j)) for i, j in zip(*np.unravel_index(order, joint.shape))
            if joint[i, j] >= min_probability and i != j]


def precompute(article: Article, solver: ClothSolver, params: HmmParameters) -> ArticleRecord:
    """Heights of all one-point grasps and the two-point simulations of reachable pairs
    (left gripper on the newly grasped lowest point, right on the previously held one)."""
    heights = one_point_heights(article, solver)
    hang = heights.max(axis=1)
    pairs, separations, positions = [], [], []
    n = article.mesh.n_vertices
    for held, lowest in reachable_pairs(heights, article.geodesics, params):
        separation = params.separation_ratio * hang[held]
        try:
            result = solver.solve(make_grasp([lowest, held], gripper_positions(separation), n))
        except SimulationDidNotConverge:
            continue
        pairs.append((lowest, held))
        separations.append(separation)
        positions.append(result.positions)
    cache = PairSimulations(np.array(pairs, dtype=np.int64).reshape(-1, 2),
                            np.array(separations), np.array(positions).reshape(-1, n, 3))
    return ArticleRecord(article.spec, article.mesh, article.landmarks, article.configurations,
                         article.default_configuration, article.geodesics, heights, cache)


def write_library(root: Path, records: list[ArticleRecord], params: HmmParameters) -> None:
    root = Path(root)
    (root / "articles").mkdir(parents=True, exist_ok=True)
    (root / "params.json").write_text(params.to_json())
    for record in records:
        folder = root / "articles" / record.name
        folder.mkdir(parents=True, exist_ok=True)
        meta = {"name": record.name, "clothing_type": record.spec.clothing_type.value,
                "dimensions": list(record.spec.dimensions), "landmarks": record.landmarks,
                "configurations": {k: list(v) for k, v in record.configurations.items()},
                "default_configuration": record.default_configuration}
        (folder / "article.json").write_text(json.dumps(meta, indent=2))
        np.savez_compressed(folder / "mesh.npz", vertices=record.mesh.vertices,
                            faces=record.mesh.faces, rim=record.mesh.rim,
                            geodesics=record.geodesics.astype(np.float32))
        np.save(folder / "heights.npy", record.heights.astype(np.float32))
        np.savez_compressed(folder / "pairs.npz", pairs=record.pairs.pairs,
                            separations=record.pairs.separations,
                            positions=record.pairs.positions.astype(np.float32))


def article_names(root: Path) -> list[str]:
    folder = Path(root) / "articles"
    return sorted(p.name for p in folder.iterdir() if (p / "article.json").is_file()) \
        if folder.is_dir() else []


def read_params(root: Path) -> HmmParameters:
    path = Path(root) / "params.json"
    return HmmParameters.from_json(path.read_text()) if path.is_file() else HmmParameters()


def read_article(root: Path, name: str) -> ArticleRecord:
    folder = Path(root) / "articles" / name
    if "/" in name or not (folder / "article.json").is_file():
        raise ClothInputError(f"article {name!r} is not in the article dataset; it holds "
                              f"{article_names(root)}")
    meta = json.loads((folder / "article.json").read_text())
    with np.load(folder / "mesh.npz") as mesh_file:
        mesh = ClothMesh(mesh_file["vertices"], mesh_file["faces"], mesh_file["rim"])
        geodesics = mesh_file["geodesics"].astype(float)
    check_manifold(mesh.vertices, mesh.faces, f"article {name!r} mesh")
    with np.load(folder / "pairs.npz") as pairs_file:
        pairs = PairSimulations(pairs_file["pairs"], pairs_file["separations"],
                                pairs_file["positions"].astype(float))
    spec = ArticleSpec(name, parse_clothing_type(meta["clothing_type"]),
                       tuple(meta["dimensions"]))  # type: ignore[arg-type]
    return ArticleRecord(spec, mesh, {k: int(v) for k, v in meta["landmarks"].items()},
                         {k: (int(v[0]), int(v[1])) for k, v in meta["configurations"].items()},
                         meta["default_configuration"], geodesics,
                         np.load(folder / "heights.npy").astype(float), pairs)


def fast_solver(record: ArticleRecord | Article) -> FastSolver:
    """The fast simulator for an article's mesh."""
    return FastSolver(strain_operator(record.mesh.vertices, record.mesh.faces),
                      record.mesh.vertices)


MIRROR_Y = np.array([1.0, -1.0, 1.0])


def two_point_configuration(record: ArticleRecord, left: int, right: int, separation: float,
                            solver: ClothSolver) -> np.ndarray:
    """The configuration with the left gripper on ``left`` and the right on ``right``,
    ``separation`` apart. The dataset's cache serves it when it holds this pair (or the
    pair swapped: the mirror image, as the strain limit is invariant under reflections) at
    this separation; otherwise it is simulated, warm-started from the cached pair scaled
    to the new separation. Raises SimulationDidNotConverge for a grasp the cloth cannot
    reach."""
    n = record.mesh.n_vertices
    grasp = make_grasp([left, right], gripper_positions(separation), n, "grasp_state")
    reach = SIGMA * float(record.geodesics[left, right])
    if separation > reach * (1 + 1e-3):
        # No σ-Lipschitz map of the surface puts two points farther apart than σ × their
        # geodesic distance: certainly infeasible, no need to let a solver find out.
        raise SimulationDidNotConverge(
            f"grasp state {[left, right]} of {record.name!r} held {separation:.3f} m apart "
            f"cannot be simulated: the cloth between them reaches at most {reach:.3f} m")
    warm = None
    for a, b, flip in ((left, right, False), (right, left, True)):
        cached = record.pairs.find(a, b)
        if cached is None:
            continue
        positions = record.pairs.positions[cached] * (MIRROR_Y if flip else 1.0)
        cached_separation = float(record.pairs.separations[cached])
        if abs(cached_separation - separation) < 1e-3:
            return np.asarray(positions)
        warm = positions.copy()
        warm[:, 1] *= separation / cached_separation
        break
    return solver.solve(grasp, warm_start=warm).positions


@dataclass
class ArticleLibrary:
    """An article dataset as a service holds it after ``@startup``: the HMM parameters, every
    article's record and its fast simulator."""

    params: HmmParameters
    records: dict[str, ArticleRecord]
    solvers: dict[str, FastSolver]

    @classmethod
    def read(cls, root: Path) -> ArticleLibrary:
        records = {name: read_article(root, name) for name in article_names(root)}
        return cls(read_params(root), records,
                   {name: fast_solver(record) for name, record in records.items()})

    @property
    def names(self) -> list[str]:
        return sorted(self.records)

    def pick(self, names: list[str], where: str = "candidate_articles") -> list[ArticleRecord]:
        """The records of ``names`` (input ``where``): at least one, none twice, each in the
        dataset."""
        if not names:
            raise ClothInputError(f"input {where!r}: the candidate set is empty; name at "
                                  f"least one of {self.names}")
        if len(set(names)) != len(names):
            raise ClothInputError(f"input {where!r}: {names} names an article twice")
        unknown = [n for n in names if n not in self.records]
        if unknown:
            raise ClothInputError(f"input {where!r}: {unknown} not in the article dataset, "
                                  f"which holds {self.names}")
        return [self.records[n] for n in names]

    def get(self, name: str, where: str = "article") -> ArticleRecord:
        """The record of one article (input ``where``)."""
        if name not in self.records:
            raise ClothInputError(f"input {where!r}: {name!r} is not in the article dataset, "
                                  f"which holds {self.names}")
        return self.records[name]

    def solver_of(self, record: ArticleRecord) -> FastSolver:
        return self.solvers[record.name]
