"""Detection of Section 2.2.4: segment the table scene, score every candidate object per
cluster (RANSAC, Algorithm 1; verification, Algorithm 2), declare by the ratio test and
rules or by multimodal blending, refine each declared pose by ICP, recover from
undersegmentation and check the scene for consistency (Sections 2.2.4.4-2.2.4.5)."""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from .blending import ClusterEvidence, blended_scores, colour_passes, declarable
from .config import DetectionConfig
from .errors import RecognitionInputError
from .geometry import Plane, invert, transform
from .model import ModelLibrary
from .pose import icp_to_cluster, ransac_pose
from .queries import ClusterQueries, cluster_queries
from .resting import ClusterOnTable, RestingModel, poses_on
from .segmentation import (
    Table,
    cluster_pixels,
    find_table,
    object_pixels,
    on_table,
    table_band,
)
from .timing import StepTimes
from .verification import verify
from .views import Camera, check_organized

REFERENCE_PIXELS = 640 * 480


@dataclass(frozen=True)
class Detection:
    label: str
    pose: np.ndarray        # 4x4 camera_from_object
    score: float


@dataclass
class ClusterScores:
    queries: ClusterQueries
    evidence: ClusterEvidence
    poses: np.ndarray       # (n, 4, 4) for evidence.objects


@dataclass
class _Hypothesis:
    obj: int
    pose: np.ndarray
    score: float
    verification: float
    mask: np.ndarray


@dataclass
class SceneArrays:
    xyz: np.ndarray
    rgb: np.ndarray
    camera: Camera
    gravity: np.ndarray | None
    table: Plane | None = None      # once segmented: the table (camera frame, normal up)

    def points(self, mask: np.ndarray) -> np.ndarray:
        """The cluster ``mask``'s points with depth, (n, 3) float64."""
        observed = self.xyz[mask].astype(np.float64)
        return observed[np.isfinite(observed).all(axis=1)]


def scene_arrays(cloud: Any) -> SceneArrays:
    """The arrays of a ``brass.PointCloud`` that detection needs, checked."""
    xyz = np.asarray(cloud.xyz, np.float32)
    rgb = None if cloud.rgb is None else np.asarray(cloud.rgb)
    check_organized(xyz, rgb, "input 'point_cloud'")
    assert rgb is not None
    if cloud.intrinsics is None:
        raise RecognitionInputError("input 'point_cloud': expected camera intrinsics with the "
                                    "organized cloud, got none")
    camera = Camera.from_any(cloud.intrinsics)
    if (camera.height, camera.width) != xyz.shape[:2]:
        raise RecognitionInputError(
            f"input 'point_cloud': intrinsics are {camera.width}x{camera.height} but the "
            f"cloud is {xyz.shape[1]}x{xyz.shape[0]}")
    if not np.isfinite(xyz).all(axis=2).any():
        raise RecognitionInputError("input 'point_cloud': every point is NaN (no depth); "
                                    "expected an organized cloud with valid depth")
    gravity = None if cloud.gravity is None else np.asarray(cloud.gravity, np.float64)
    if gravity is not None and not np.linalg.norm(gravity) > 0:
        raise RecognitionInputError("input 'point_cloud': gravity must be a non-zero vector")
    return SceneArrays(xyz, rgb, camera, gravity)


class Recognizer:
    """Detects the library's objects in organized colour point clouds."""

    def __init__(self, library: ModelLibrary, *, config: DetectionConfig | None = None):
        self.library = library
        # by default blending when the library has learned weights, at its calibration
        self.config = config or library.default_config()
        self.modality = "keypoint" if self.config.keypoint_models else "sift"
        self.index = library.index(self.modality)
        self.surface = np.array([o.surface_voxels for o in library.objects], float)
        if (self.config.blending and library.blending is None):
            raise RecognitionInputError(
                "config: blending is on but the model library has no blending weights "
                "(train them with blending_examples > 0, or set blending=False)")
        if self.config.blending and not self.config.verification:
            raise RecognitionInputError(
                "config: blending weighs the verification scores, but verification is off "
                "(set verification=True, or blending=False)")
        for obj in library.objects:
            for model in obj.features.values():
                _ = model.tree
        self.resting = [RestingModel.of(obj) for obj in library.objects]
        self._colour_trees: dict[int, Any] = {}

    # -- scoring -----------------------------------------------------------------------

    def score_cluster(self, rgb: np.ndarray, xyz: np.ndarray, mask: np.ndarray,
                      camera: Camera, exclude: frozenset[int] = frozenset(),
                      grid_offset: int = 0, times: StepTimes | None = None,
                      table: Plane | None = None) -> ClusterScores:
        """Every candidate object's best pose for the cluster and its scores. With the
        ``table`` (camera frame, normal up), resting poses (``resting``) compete with the
        RANSAC pose, and a few objects whose colours the cluster shows are candidates even
        without SIFT correspondences."""
        times = times if times is not None else StepTimes()
        cfg = self.config
        q = cluster_queries(rgb, xyz, mask, camera.fx, self.library.features, cfg, grid_offset,
                            times)
        start = time.perf_counter()
        correspondences = self._correspondences(q, exclude)
        resting = table is not None and cfg.resting_poses and cfg.verification
        if resting:
            start = times.add("RANSAC pose estimation", start)
            correspondences += self._colour_candidates(q, exclude | {o for o, _ in
                                                                     correspondences})
            start = times.add("Colour candidates", start)
        rng = np.random.default_rng(cfg.seed)
        objects, raw, poses = [], [], []
        for obj, (query_pts, model_pts) in correspondences:
            hypothesis = ransac_pose(query_pts, model_pts, cfg.ransac_iterations,
                                     cfg.epsilon_3d_m, rng)
            objects.append(obj)
            poses.append(hypothesis.camera_from_object)
            raw.append([hypothesis.inliers, 0, 0, 0])
        start = times.add("RANSAC pose estimation", start)
        alternatives: list[list[np.ndarray]] = [[] for _ in objects]
        standing = ClusterOnTable.of(table, q.color.points) if resting and table else None
        if standing is not None:
            for row, obj in enumerate(objects):
                model = self.resting[obj]
                if model is not None:
                    alternatives[row] = [p for p, _ in poses_on(model, standing)]
            start = times.add("Resting poses", start)
        if cfg.verification:
            for row, obj in enumerate(objects):
                candidates = ([poses[row]] if raw[row][0] >= 3 else []) + alternatives[row]
                best, best_value = None, -1.0
                for pose in candidates:
                    scores = self._verify(obj, pose, q, times)
                    value = float(np.sum(scores / np.maximum(
                        [len(q.sift), len(q.color), len(q.shape)], 1)))
                    if value > best_value:
                        best, best_value = (pose, scores), value
                if best is None:
                    continue
                # s^NN stays RANSAC's (the SIFT evidence for the object); the pose and its
                # verification scores are the better of RANSAC's and the resting ones
                poses[row], scores = best
                raw[row][1:] = [int(v) for v in scores]
        ids = np.asarray(objects, np.int64)
        evidence = ClusterEvidence(
            ids, np.asarray(raw, float).reshape(-1, 4),
            np.array([len(q.sift), len(q.color), len(q.shape)], float), q.saturation,
            q.gradient_fraction, q.voxels / np.maximum(self.surface[ids], 1.0))
        return ClusterScores(q, evidence, np.asarray(poses).reshape(-1, 4, 4))

    def _verify(self, obj: int, pose: np.ndarray, q: ClusterQueries,
                times: StepTimes) -> np.ndarray:
        """Algorithm 2's s^SIFT, s^color and s^shape of ``pose``."""
        cfg, model = self.config, self.library.objects[obj]
        start = time.perf_counter()
        sift = verify(model.feature(self.modality), pose, q.sift.points, q.sift.descriptors,
                      cfg.epsilon_3d_m, cfg.epsilon_sift)
        start = times.add("Verification score, SIFT", start)
        color = verify(model.feature("color"), pose, q.color.points, q.color.descriptors,
                       cfg.epsilon_3d_m, cfg.epsilon_color)
        start = times.add("Verification score, color", start)
        shape = 0
        if cfg.use_shape:
            shape = verify(model.feature("shape"), pose, q.shape.points, q.shape.descriptors,
                           cfg.epsilon_3d_m, cfg.epsilon_shape)
            times.add("Verification score, shape", start)
        return np.array([sift, color, shape], float)

    def _colour_candidates(self, q: ClusterQueries, exclude: set[int] | frozenset[int]
                           ) -> list[tuple[int, tuple[np.ndarray, np.ndarray]]]:
        """Objects without SIFT correspondences here whose colours cover most of the
        cluster's (an untextured cup), best first: candidates for resting poses only."""
        if len(q.color) < 10:
            return []
        covered = []
        for obj, model in enumerate(self.library.objects):
            if obj in exclude or self.resting[obj] is None:
                continue
            tree = self._colour_trees.get(obj)
            if tree is None:
                tree = self._colour_trees[obj] = cKDTree(model.feature("color").descriptors)
            dist, _ = tree.query(q.color.descriptors, k=1,
                                 distance_upper_bound=self.config.epsilon_color)
            covered.append((float(np.isfinite(dist).mean()), obj))
        covered.sort(reverse=True)
        empty = (np.zeros((0, 3)), np.zeros((0, 3)))
        return [(obj, empty) for share, obj in covered[:self.config.colour_candidates]
                if share >= self.config.colour_candidate_share]

    def _correspondences(self, q: ClusterQueries, exclude: frozenset[int]
                         ) -> list[tuple[int, tuple[np.ndarray, np.ndarray]]]:
        if len(q.sift) < 3:
            return []
        index, distance = self.index.search(q.sift.descriptors, self.config.knn)
        owners = np.where(distance <= self.config.max_match_distance, self.index.owner[index], -1)
        rows = self.index.row[index]
        found = []
        for obj in np.unique(owners):
            if obj < 0 or int(obj) in exclude:
                continue
            has = owners == obj
            first = np.argmax(has, axis=1)
            sel = np.flatnonzero(has.any(axis=1))
            model_rows = rows[sel, first[sel]]
            points = self.library.objects[int(obj)].feature(self.modality).points
            found.append((int(obj), (q.sift.points[sel], points[model_rows].astype(np.float64))))
        found.sort(key=lambda item: -len(item[1][0]))
        return found[:self.config.max_candidates]

    # -- declaring -----------------------------------------------------------------------

    def decide(self, scores: ClusterScores, candidates: np.ndarray | None = None
               ) -> tuple[int, float] | None:
        """Row of the declared object in ``scores`` and its score, or None; with
        ``candidates`` (a boolean mask of the rows) among those alone."""
        e, cfg = scores.evidence, self.config
        if candidates is not None:
            rows = np.flatnonzero(candidates)
            decision = self.decide(replace(scores, evidence=e.only(candidates)))
            return None if decision is None else (int(rows[decision[0]]), decision[1])
        if len(e.objects) == 0:
            return None
        if cfg.blending and self.library.blending is not None:
            eligible = declarable(e, cfg)
            if not eligible.any():
                return None
            blended = blended_scores(self.library.blending, e, cfg.metafeatures)
            blended[~eligible] = -np.inf
            row = int(np.argmax(blended))
            key = "metafeatures" if cfg.metafeatures else "plain"
            threshold = (self.library.blending.thresholds[key] if cfg.blend_threshold is None
                         else cfg.blend_threshold)
            return (row, float(blended[row])) if blended[row] > threshold else None
        if e.raw[:, 0].max() < cfg.min_inliers:
            return None
        return self._rules(e)

    def _rules(self, e: ClusterEvidence) -> tuple[int, float] | None:
        """Section 2.2.4.2: the colour ratio check drops the hypotheses whose colour the
        pose contradicts; of the rest the best by s^NN must pass the ratio test against the
        runner-up and rank first in at least half of the model scores. Without verification
        (Table 2.6) only the ratio test on s^NN is left."""
        cfg = self.config
        passes = self._colour_passes(e) if cfg.verification else np.ones(len(e.objects), bool)
        left = np.flatnonzero(passes)
        if len(left) == 0:
            return None
        raw = e.raw[left]
        order = np.argsort(-raw[:, 0], kind="stable")
        best = int(order[0])
        if raw[best, 0] < cfg.min_inliers:
            return None
        second = raw[order[1], 0] if len(order) > 1 else 0.0
        if second > 0 and raw[best, 0] / second < cfg.ratio_nn:
            return None
        if not cfg.verification:
            return int(left[best]), float(raw[best, 0])
        columns = [0, 1, 2] + ([3] if cfg.use_shape else [])
        firsts = sum(raw[best, j] >= raw[:, j].max() for j in columns)
        if firsts * 2 < len(columns):
            return None
        return int(left[best]), float(raw[best, 0])

    def _colour_passes(self, e: ClusterEvidence) -> np.ndarray:
        """Which hypotheses pass the colour ratio check s^color / |F^color| > r_color.
        Applied to each hypothesis before ranking: a wrong object that collects more
        RANSAC inliers (a blue cup on a green cup's SIFT) must not veto the right one."""
        return colour_passes(e, self.config.ratio_color)

    # -- the scene -----------------------------------------------------------------------

    def detect(self, cloud: Any, times: StepTimes | None = None) -> list[Detection]:
        times = times if times is not None else StepTimes()
        scene = scene_arrays(cloud)
        start = time.perf_counter()
        table, masks = self.segment(scene)
        scene = replace(scene, table=table.plane)
        min_points = self._min_points(scene.camera)
        times.add("Segmentation", start)
        accepted = self._detect_clusters(scene, masks, times, table.plane)
        if self.config.undersegmentation and accepted:
            start = time.perf_counter()
            rest = self.unexplained(scene, accepted, min_points)
            times.add("Segmentation", start)
            accepted += self._detect_clusters(scene, rest, times, table.plane)
        if self.config.scene_consistency:
            start = time.perf_counter()
            accepted = self._consistent(accepted)
            times.add("Scene consistency", start)
        return [Detection(self.library.objects[h.obj].label, h.pose, h.score)
                for h in accepted]

    def segment(self, scene: SceneArrays) -> tuple[Table, list[np.ndarray]]:
        """The table and the clusters above it (Section 2.2.4.1)."""
        rng = np.random.default_rng(self.config.seed)
        table = find_table(scene.xyz, scene.gravity, self.config, rng)
        candidates = object_pixels(scene.xyz, table, self.config)
        return table, cluster_pixels(scene.xyz, candidates, self.config,
                                     self._min_points(scene.camera))

    def _min_points(self, camera: Camera) -> int:
        return max(20, int(self.config.min_cluster_points * camera.width * camera.height
                           / REFERENCE_PIXELS))

    def _detect_clusters(self, scene: SceneArrays, masks: list[np.ndarray],
                         times: StepTimes, table: Plane | None) -> list[_Hypothesis]:
        found = []
        for mask in masks:
            scores = self.score_cluster(scene.rgb, scene.xyz, mask, scene.camera, times=times,
                                        table=table)
            hypothesis = self._declare(scene, scores, mask, times)
            if hypothesis is not None:
                found.append(hypothesis)
        return found

    def _declare(self, scene: SceneArrays, scores: ClusterScores, mask: np.ndarray,
                 times: StepTimes) -> _Hypothesis | None:
        """The cluster's declared object, its pose refined; with scene consistency, one the
        observed depth supports and whose model explains the cluster (Section 2.2.4.5).
        A declared pose the depth contradicts says the pose is wrong, not that the cluster
        holds no library object: that object is no longer a candidate and the decision is
        made again among the rest (``declarations_per_cluster`` times at most), where the
        explained check is on to judge what comes next. A pose the depth supports whose
        model leaves the cluster unexplained is an imposter's sign, and ends the cluster."""
        cfg, e = self.config, scores.evidence
        candidates = np.ones(len(e.objects), bool)
        again = cfg.scene_consistency and cfg.explained_min_fraction > 0
        for _ in range(cfg.declarations_per_cluster if again else 1):
            start = time.perf_counter()
            decision = self.decide(scores, candidates)
            times.add("Declaration (rules or blending)", start)
            if decision is None:
                return None
            row, score = decision
            obj, pose = int(e.objects[row]), scores.poses[row]
            if cfg.refine_pose:
                start = time.perf_counter()
                pose = self.refine_pose(scene, obj, pose, mask)
                times.add("Pose refinement (ICP)", start)
            hypothesis = _Hypothesis(obj, pose, score, float(e.raw[row, 1:].sum()), mask)
            if not cfg.scene_consistency:
                return hypothesis
            start = time.perf_counter()
            supported = self.supported(scene, obj, pose) >= cfg.consistency_min_fraction
            holds = supported and self._explains(scene, hypothesis)
            times.add("Scene consistency", start)
            if holds:
                return hypothesis
            if supported:
                return None
            candidates[row] = False
        return None

    def _explains(self, scene: SceneArrays, h: _Hypothesis) -> bool:
        """Whether ``h``'s model explains its cluster where it stands (always, with the
        explained check off)."""
        cfg = self.config
        return (cfg.explained_min_fraction <= 0
                or self.explained(scene, h.obj, h.pose, h.mask) >= cfg.explained_min_fraction)

    def refine_pose(self, scene: SceneArrays, obj: int, pose: np.ndarray,
                    mask: np.ndarray) -> np.ndarray:
        """``pose`` of library object ``obj`` refined by ICP onto the cluster ``mask``'s
        points, kept if the observed depth agrees with it at least as well (Section
        2.2.4.5's check, so a refinement that slid onto a neighbour is not taken)."""
        observed = scene.points(mask)
        surface = self.library.objects[obj].feature("color")
        if len(observed) < 6 or len(surface) == 0:
            return pose
        cfg = self.config
        observed = observed[::max(1, len(observed) // cfg.icp_max_points)]
        refined = icp_to_cluster(pose, observed, surface.points.astype(np.float64),
                                 surface.tree, cfg.icp_iterations, cfg.icp_start_m,
                                 cfg.icp_end_m)
        if self.supported(scene, obj, refined) >= self.supported(scene, obj, pose):
            return refined
        return pose

    def unexplained(self, scene: SceneArrays, accepted: list[_Hypothesis],
                     min_points: int) -> list[np.ndarray]:
        """Pixels of the accepted clusters that the accepted objects do not explain,
        re-segmented (Section 2.2.4.4)."""
        left = np.zeros(scene.xyz.shape[:2], bool)
        for h in accepted:
            model = self.library.objects[h.obj]
            rows, cols = np.nonzero(h.mask)
            local = transform(invert(h.pose), scene.xyz[rows, cols].astype(np.float64))
            tree = model.feature("color").tree
            dist, _ = tree.query(local, k=1, distance_upper_bound=0.015)
            outside = ~np.isfinite(dist)
            left[rows[outside], cols[outside]] = True
        return cluster_pixels(scene.xyz, left, self.config, min_points)

    def _consistent(self, accepted: list[_Hypothesis]) -> list[_Hypothesis]:
        """The declared hypotheses (each already one the observed depth supports, by
        ``_declare``), best verified first; a second one of the same object is dropped when
        it overlaps the first or, with ``one_per_instance``, anywhere: a library model is
        one physical object (a lookalike imposter, the blue marker taken for the black one,
        is the usual second)."""
        kept: list[_Hypothesis] = []
        for h in sorted(accepted, key=lambda h: -h.verification):
            if any(k.obj == h.obj and self._same_place(k, h) for k in kept):
                continue
            kept.append(h)
        return kept

    def _same_place(self, kept: _Hypothesis, h: _Hypothesis) -> bool:
        if self.config.one_per_instance:
            return True
        gap = np.linalg.norm(kept.pose[:3, 3] - h.pose[:3, 3])
        return bool(gap < 0.5 * self.library.objects[h.obj].diameter)

    def explained(self, scene: SceneArrays, obj: int, pose: np.ndarray,
                  mask: np.ndarray) -> float:
        """Of the cluster ``mask``'s points where ``pose`` stands the object, the share its
        surface explains: within ``explained_distance_m`` of the model's training cloud.
        Where the model stands is its footprint on the table dilated by
        ``explained_footprint_m`` (everywhere, without a table): a neighbour that the
        segmentation left in the cluster is not the model's to explain, whatever stands
        above the footprint is."""
        cfg, model = self.config, self.library.objects[obj]
        observed = scene.points(mask)
        if len(observed) == 0 or len(model.cloud) == 0:
            return 0.0
        if scene.table is not None:
            plane = scene.table
            posed = transform(pose, model.cloud[:: max(1, len(model.cloud) // 2000)]
                              .astype(np.float64))
            flat_model = posed - np.outer(plane.distance(posed), plane.normal)
            flat = observed - np.outer(plane.distance(observed), plane.normal)
            gap, _ = cKDTree(flat_model).query(flat, distance_upper_bound=
                                               cfg.explained_footprint_m)
            observed = observed[np.isfinite(gap)]
            if len(observed) == 0:
                return 0.0
        gap, _ = model.cloud_tree.query(transform(invert(pose), observed),
                                        distance_upper_bound=cfg.explained_distance_m)
        return float(np.isfinite(gap).mean())

    def supported(self, scene: SceneArrays, obj: int, pose: np.ndarray) -> float:
        """Of the model points ``pose`` puts in view, the fraction the observed depth
        agrees with rather than sees through (Section 2.2.4.5). Where the camera sees the
        table, a model point higher above it than ``consistency_table_height_m`` (or the
        table's noise band there, if higher) is seen through even within the depth
        tolerance: a fatter marker's model laid over a thin one stands a few millimetres
        out over the table all along its sides."""
        model = self.library.objects[obj]
        cloud = model.cloud[:: max(1, len(model.cloud) // 2000)].astype(np.float64)
        points = transform(pose, cloud)
        points = points[points[:, 2] > 0.05]
        uv = np.rint(scene.camera.project(points)).astype(np.int64)
        inside = ((uv[:, 0] >= 0) & (uv[:, 0] < scene.camera.width) & (uv[:, 1] >= 0)
                  & (uv[:, 1] < scene.camera.height))
        observed = scene.xyz[uv[inside, 1], uv[inside, 0]].astype(np.float64)
        points = points[inside]
        known = np.isfinite(observed).all(axis=1)
        observed, points = observed[known], points[known]
        tolerance = self.config.consistency_tolerance
        agree = np.abs(observed[:, 2] - points[:, 2]) < tolerance
        through = observed[:, 2] > points[:, 2] + tolerance
        if scene.table is not None:
            # what counts as table rises with the depth noise (6.9 mm at 1.2 m): where a
            # thin object's own low edge is seen as table, its model points no higher than
            # that band are no sign of seeing through
            raised = scene.table.distance(points) > np.maximum(
                self.config.consistency_table_height_m, table_band(points, self.config))
            over_table = raised & on_table(observed, scene.table, self.config)
            agree &= ~over_table
            through |= over_table
        total = agree.sum() + through.sum()
        return float(agree.sum() / total) if total else 0.0
