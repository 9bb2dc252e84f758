"""Objects the recognizer used to miss, measured on the bench's scenes: flat objects cut
away with the table, objects mostly hidden (too few pixels for a cluster), the top of a box
taken for the table, a wrong object's RANSAC score vetoing the right one, and small objects
with too few dense queries; and the false alarm that finding thin objects brought, a
lookalike reported as a second copy."""

from __future__ import annotations

import cv2
import numpy as np
from brass_recognition.blending import ClusterEvidence
from brass_recognition.config import DetectionConfig, FeatureConfig
from brass_recognition.model import Blending
from brass_recognition.queries import cluster_queries
from brass_recognition.recognizer import ClusterScores, Recognizer, _Hypothesis
from brass_recognition.segmentation import cluster_pixels, find_table, object_pixels
from brass_recognition.timing import StepTimes

from .test_recognition_errors import black_table_scene, tiny_library

W, H, F = 640, 480, 525.0
DOWN = np.array([0.0, 0.0, 1.0])   # the camera looks straight down onto the table


def organized(depth: np.ndarray) -> np.ndarray:
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    return np.stack([(u - W / 2) / F * depth, (v - H / 2) / F * depth, depth],
                    axis=2).astype(np.float32)


def noisy_table(seed: int = 0, distance: float = 1.0) -> np.ndarray:
    """Table depth with the benchmark's measured height noise: about 2 mm at 1 m."""
    return distance + np.random.default_rng(seed).normal(0.0, 0.002, (H, W))


def segments(xyz: np.ndarray, config: DetectionConfig) -> list[np.ndarray]:
    table = find_table(xyz, DOWN, config, np.random.default_rng(0))
    return cluster_pixels(xyz, object_pixels(xyz, table, config), config,
                          config.min_cluster_points)


def test_a_marker_lying_flat_on_a_noisy_table_is_its_own_cluster():
    depth = noisy_table()
    marker = np.zeros((H, W), bool)
    marker[236:244, 280:360] = True          # 12 cm x 1.5 cm at 1 m
    depth[marker] -= 0.012                   # 1.2 cm tall: under the old 8 mm + 6 mm/m^2
    found = segments(organized(depth), DetectionConfig())
    assert len(found) == 1
    assert (found[0] & marker).sum() >= 0.8 * marker.sum()


def test_the_visible_corner_of_an_object_hidden_behind_another_is_a_cluster():
    depth = noisy_table(2)
    corner = np.zeros((H, W), bool)
    corner[300:308, 200:210] = True          # 80 px of a glue stick, the rest behind a box
    depth[corner] -= 0.03
    found = segments(organized(depth), DetectionConfig())
    assert len(found) == 1                   # and no cluster of the table's noise
    assert (found[0] & corner).sum() >= 0.8 * corner.sum()


def test_the_top_of_a_box_on_the_table_is_not_taken_for_the_table():
    depth = noisy_table(1)
    box = np.zeros((H, W), bool)
    box[150:300, 250:400] = True              # a 28 cm box, 10 cm tall: 7% of the view
    depth[box] -= 0.10
    xyz = organized(depth)
    config = DetectionConfig()
    table = find_table(xyz, DOWN, config, np.random.default_rng(0))
    assert abs(table.plane.distance(np.array([[0.0, 0.0, 1.0]]))[0]) < 0.005
    found = segments(xyz, config)
    assert any((mask & box).sum() >= 0.8 * box.sum() for mask in found)


def declared(raw: list[list[float]]) -> tuple[int, float] | None:
    """What the rules declare for candidates with raw scores (s^NN, s^SIFT, s^color,
    s^shape), of 100 SIFT, 40 colour and 50 shape queries."""
    e = ClusterEvidence(np.arange(len(raw)), np.asarray(raw, float),
                        np.array([100.0, 40.0, 50.0]), 0.3, 0.2, np.ones(len(raw)))
    scores = ClusterScores(None, e, np.tile(np.eye(4), (len(raw), 1, 1)))  # type: ignore[arg-type]
    return Recognizer(tiny_library(), config=DetectionConfig(blending=False)).decide(scores)


def test_a_wrong_object_whose_colour_the_pose_contradicts_does_not_veto_the_right_one():
    # a blue cup collecting more RANSAC inliers on a green cup's SIFT, no colour agreeing
    found = declared([[40, 30, 0, 20], [25, 20, 30, 25]])
    assert found is not None and found[0] == 1


def test_blending_declares_no_object_whose_colour_the_pose_contradicts():
    # a lookalike's many RANSAC inliers and shape matches, with 1 of 40 colours agreeing
    raw = [[60.0, 50.0, 1.0, 45.0], [30.0, 25.0, 36.0, 20.0]]
    e = ClusterEvidence(np.arange(2), np.asarray(raw), np.array([100.0, 40.0, 50.0]), 0.3,
                        0.2, np.ones(2))
    scores = ClusterScores(None, e, np.tile(np.eye(4), (2, 1, 1)))  # type: ignore[arg-type]
    library = tiny_library()
    library.blending = Blending({"plain": [1.0, 1.0, 0.2, 1.0, 1.0]}, {"plain": 0.5})
    at = {ratio: Recognizer(library, config=DetectionConfig(metafeatures=False,
                                                            ratio_color=ratio)).decide(scores)
          for ratio in (0.0, 0.6)}
    assert at[0.0] is not None and at[0.0][0] == 0      # without the check the lookalike wins
    assert at[0.6] is not None and at[0.6][0] == 1


def test_no_hypothesis_passing_the_colour_check_declares_nothing():
    assert declared([[40, 30, 10, 20], [25, 20, 20, 25]]) is None


def test_a_small_object_gets_enough_dense_queries_for_ransac():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    xyz = organized(np.full((H, W), 1.0))
    mask = np.zeros((H, W), bool)
    mask[200:224, 300:324] = True            # a 4.5 cm lemon seen from 1 m
    queries = cluster_queries(rgb, xyz, mask, F, FeatureConfig(), DetectionConfig())
    assert len(queries.sift) >= 50           # the old 5 px grid gave 25


def test_a_dimly_lit_surface_keeps_its_sift_queries():
    # a faint texture (an untextured cup's shading) that passes the models' contrast in
    # the training light, seen at 0.6 of that light
    rng = np.random.default_rng(0)
    noise = cv2.GaussianBlur(rng.normal(0.0, 1.0, (H, W)).astype(np.float32), (0, 0), 2.0)
    noise /= noise.std()
    xyz = organized(np.full((H, W), 1.0))
    mask = np.zeros((H, W), bool)
    mask[180:300, 260:380] = True

    def sift_queries(gain: float, config: DetectionConfig) -> int:
        grey = np.clip((120.0 + 20.0 * noise) * gain, 0, 255)
        rgb = np.repeat(grey[:, :, None], 3, axis=2).astype(np.uint8)
        return len(cluster_queries(rgb, xyz, mask, F, FeatureConfig(), config).sift)

    full_share = DetectionConfig(query_contrast_share=1.0)
    lit = sift_queries(1.0, full_share)
    assert lit > 1000
    assert sift_queries(0.6, full_share) < 0.1 * lit     # the models' own threshold drops it
    assert sift_queries(0.6, DetectionConfig()) >= 0.9 * lit


def test_a_library_object_is_reported_once_per_scene():
    # the blue marker imposter taken for the black marker beside the real one
    recognizer = Recognizer(tiny_library(), config=DetectionConfig(blending=False))
    mask = np.ones((48, 64), bool)
    real, lookalike = np.eye(4), np.eye(4)
    real[:3, 3] = [-0.1, 0.0, 0.63]
    lookalike[:3, 3] = [0.1, 0.0, 0.63]        # two diameters away
    kept = recognizer._consistent([_Hypothesis(0, lookalike, 20, 30, mask),
                                   _Hypothesis(0, real, 40, 90, mask)])
    assert [h.pose[0, 3] for h in kept] == [-0.1]


def test_a_declared_pose_the_depth_contradicts_makes_way_for_the_next_candidate():
    # willow_0009 of the bench: a clamp's pose collects the most RANSAC inliers on a glue
    # stick and so ranks first, but the observed depth contradicts it; the glue stick's
    # pose, which the depth supports, scores below the threshold only while the clamp is
    # there to rank first
    raw = [[60.0, 50.0, 30.0, 5.0], [50.0, 40.0, 36.0, 40.0]]
    e = ClusterEvidence(np.arange(2), np.asarray(raw), np.array([100.0, 40.0, 50.0]), 0.3,
                        0.2, np.ones(2))
    poses = np.tile(np.eye(4), (2, 1, 1))
    poses[1, 0, 3] = 0.05
    scores = ClusterScores(None, e, poses)  # type: ignore[arg-type]
    weights = np.zeros((8, 5))
    weights[4, 4] = 1.0        # ranked first by RANSAC inliers, times the relative s^NN
    weights[0, 2] = 0.5        # and half the colour score
    library = tiny_library()
    library.blending = Blending({"metafeatures": weights.ravel().tolist()},
                                {"metafeatures": 0.5})
    scene, mask = black_table_scene(0.6), np.ones((48, 64), bool)

    def declared(clamp_supported: float = 0.4, clamp_explained: float = 1.0,
                 **settings: float) -> int | None:
        recognizer = Recognizer(library, config=DetectionConfig(refine_pose=False, **settings))
        recognizer.supported = (  # type: ignore[method-assign]
            lambda scene, obj, pose: clamp_supported if obj == 0 else 1.0)
        recognizer.explained = (  # type: ignore[method-assign]
            lambda scene, obj, pose, mask: clamp_explained if obj == 0 else 1.0)
        found = recognizer._declare(scene, scores, mask, StepTimes())
        return None if found is None else found.obj

    assert Recognizer(library, config=DetectionConfig()).decide(scores) == (0, 1.375)
    assert declared() == 1
    assert declared(declarations_per_cluster=1) is None      # one declaration: nothing
    assert declared(consistency_min_fraction=0.3) == 0       # the clamp's pose holds there
    assert declared(consistency_min_fraction=1.1) is None    # neither holds
    # without the explained check nothing judges what would come next
    assert declared(explained_min_fraction=0.0) is None
    # a pose the depth supports that leaves the cluster unexplained: an imposter's sign
    assert declared(clamp_supported=1.0, clamp_explained=0.5) is None
