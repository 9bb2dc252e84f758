"""The building blocks on small synthetic data: RANSAC pose from correspondences with
outliers (Algorithm 1), verification counts (Algorithm 2), dense SIFT, voxel averaging,
the scene consistency check (the observed depth's support of a pose, the share of its
cluster a pose explains) and the trimmed training mesh."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest
from brass_recognition.blending import ClusterEvidence
from brass_recognition.config import DetectionConfig, FeatureConfig, TrainingConfig
from brass_recognition.errors import RecognitionInputError
from brass_recognition.features import DenseSift, cell_pixels, color_of
from brass_recognition.geometry import Plane, transform, voxel_groups
from brass_recognition.meshing import MergedCloud, poisson_mesh
from brass_recognition.model import Blending, FeatureModel, ModelLibrary, ObjectModel
from brass_recognition.pose import icp_to_cluster, ransac_pose
from brass_recognition.recognizer import Recognizer
from brass_recognition.timing import StepTimes
from brass_recognition.verification import verify
from brass_recognition.views import Camera
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from .test_recognition_errors import K, black_table_scene, table_cloud, tiny_library


def random_pose(seed: int) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = Rotation.random(random_state=seed).as_matrix()
    pose[:3, 3] = [0.1, -0.05, 0.8]
    return pose


def test_ransac_recovers_the_pose_despite_most_correspondences_being_wrong():
    rng = np.random.default_rng(0)
    model = rng.uniform(-0.05, 0.05, (200, 3))
    pose = random_pose(1)
    query = transform(pose, model) + rng.normal(0, 0.001, model.shape)
    wrong = rng.random(len(model)) < 0.7
    query[wrong] = transform(pose, rng.uniform(-0.05, 0.05, (wrong.sum(), 3)))
    found = ransac_pose(query, model, 400, 0.01, np.random.default_rng(1))
    assert found.inliers >= (~wrong).sum() * 0.95
    assert np.abs(found.camera_from_object - pose).max() < 0.01


def test_ransac_without_enough_correspondences_scores_zero():
    assert ransac_pose(np.zeros((2, 3)), np.zeros((2, 3)), 10, 0.01,
                       np.random.default_rng(0)).inliers == 0


def test_verification_counts_features_explained_by_the_pose():
    rng = np.random.default_rng(2)
    points = rng.uniform(-0.05, 0.05, (300, 3)).astype(np.float32)
    descriptors = rng.random((300, 8)).astype(np.float32)
    model = FeatureModel(points, descriptors)
    pose = random_pose(3)
    seen = transform(pose, points[:100].astype(np.float64))
    assert verify(model, pose, seen, descriptors[:100], 0.005, 0.1) == 100
    # the right places with other descriptors, or the right descriptors elsewhere: nothing
    assert verify(model, pose, seen, rng.random((100, 8)).astype(np.float32), 0.005, 0.1) < 5
    assert verify(model, random_pose(4), seen, descriptors[:100], 0.005, 0.1) < 5


def test_dense_sift_is_metric_a_patch_twice_as_far_describes_alike():
    rng = np.random.default_rng(5)
    texture = (rng.random((40, 40)) * 255).astype(np.float32)
    import cv2
    near = cv2.resize(texture, (320, 320), interpolation=cv2.INTER_LINEAR)
    far = cv2.resize(texture, (160, 160), interpolation=cv2.INTER_LINEAR)
    config = FeatureConfig()
    d_near, _ = DenseSift(near).describe(np.array([160]), np.array([160]),
                                          cell_pixels(np.array([0.5]), 500.0, config))
    d_far, _ = DenseSift(far).describe(np.array([80]), np.array([80]),
                                        cell_pixels(np.array([1.0]), 500.0, config))
    d_other, _ = DenseSift(far).describe(np.array([40]), np.array([110]),
                                          cell_pixels(np.array([1.0]), 500.0, config))
    assert np.linalg.norm(d_near - d_far) < 0.5 * np.linalg.norm(d_near - d_other)
    assert abs(np.linalg.norm(d_near) - 1) < 1e-5


def test_voxel_groups_average_within_each_voxel():
    points = np.array([[0.001, 0.001, 0.001], [0.002, 0.003, 0.004], [0.012, 0.0, 0.0]])
    groups = voxel_groups(points, 0.005)
    assert groups.count == 2
    means = groups.mean(np.array([[1.0], [3.0], [10.0]]))
    assert sorted(means.ravel().tolist()) == [2.0, 10.0]


def test_a_hypothesis_floating_in_front_of_the_table_is_inconsistent():
    recognizer = Recognizer(tiny_library(), config=DetectionConfig(blending=False))
    scene = black_table_scene(0.6)
    on_table, floating = np.eye(4), np.eye(4)
    on_table[2, 3] = 0.6 + 0.03     # the cube's near face on the table surface
    floating[2, 3] = 0.4            # where the camera sees the table through it
    assert recognizer.supported(scene, 0, on_table) > 0.3
    assert recognizer.supported(scene, 0, floating) == 0.0
    # the cube's points lie up to 3 cm from its centre, here 1 cm in front of the table: at
    # a tolerance of 5 mm more of them count as seen through than at the default 2 cm
    near = np.eye(4)
    near[2, 3] = 0.6 - 0.01
    strict = Recognizer(tiny_library(), config=DetectionConfig(blending=False,
                                                               consistency_tolerance=0.005))
    assert strict.supported(scene, 0, near) < recognizer.supported(scene, 0, near) < 1.0


def box_surface(n: int, seed: int, half: tuple[float, float, float] = (0.05, 0.03, 0.02)
                ) -> np.ndarray:
    """``n`` points on the faces of a box of half-sizes ``half``, centred at the origin."""
    rng = np.random.default_rng(seed)
    points = rng.uniform(-1, 1, (n, 3))
    face = rng.integers(0, 3, n)
    points[np.arange(n), face] = np.sign(points[np.arange(n), face])
    return points * np.array(half)


def test_icp_pulls_a_pose_a_centimetre_off_onto_the_visible_side_of_the_object():
    surface = box_surface(6000, 0)
    true = np.eye(4)
    true[:3, :3] = Rotation.from_euler("xyz", [20, -10, 35], degrees=True).as_matrix()
    true[:3, 3] = (0.05, -0.02, 0.8)
    seen = transform(true, box_surface(3000, 1))
    seen = seen[seen[:, 2] < true[2, 3]]            # roughly the side facing the camera
    seen += np.random.default_rng(2).normal(0, 0.001, seen.shape)
    neighbour = transform(true, box_surface(300, 3, (0.02, 0.02, 0.02))) + (0.12, 0, 0)
    observed = np.vstack([seen, neighbour])          # another object shares the cluster
    start = true.copy()
    start[:3, :3] = Rotation.from_euler("z", 6, degrees=True).as_matrix() @ true[:3, :3]
    start[:3, 3] += (0.008, -0.005, 0.004)
    refined = icp_to_cluster(start, observed, surface, cKDTree(surface), 20, 0.02, 0.006)
    assert np.linalg.norm(start[:3, 3] - true[:3, 3]) > 0.009
    assert np.linalg.norm(refined[:3, 3] - true[:3, 3]) < 0.001
    cosine = (np.trace(refined[:3, :3].T @ true[:3, :3]) - 1) / 2
    assert np.degrees(np.arccos(np.clip(cosine, -1, 1))) < 1.0


def plate_library() -> ModelLibrary:
    """One object: a 10 cm square plate, its surface points 2 mm apart in its z = 0 plane."""
    grid = np.arange(-0.05, 0.05, 0.002)
    x, y = np.meshgrid(grid, grid)
    points = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)]).astype(np.float32)
    n = len(points)
    features = {"sift": FeatureModel(points, np.zeros((n, 128), np.float32)),
                "color": FeatureModel(points, np.zeros((n, 3), np.float32)),
                "shape": FeatureModel(points, np.zeros((n, 60), np.float32)),
                "keypoint": FeatureModel(points[:10], np.zeros((10, 128), np.float32))}
    plate = ObjectModel("plate", points, np.array([[0, 1, 2]], np.int32), points, features,
                        400, 0.14)
    return ModelLibrary([plate], FeatureConfig())


def tilted_plate_in_front_of_the_table() -> tuple[np.ndarray, np.ndarray]:
    """A pose 1.5 cm in front of the table (0.6 m away) and tilted by 5 degrees, and the
    cluster under it."""
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_euler("x", 5, degrees=True).as_matrix()
    pose[2, 3] = 0.6 - 0.015
    mask = np.zeros((48, 64), bool)
    mask[19:29, 27:37] = True                      # about 10 cm square at 0.6 m
    return pose, mask


def test_refining_lays_a_plate_posed_in_front_of_the_table_onto_it():
    recognizer = Recognizer(plate_library(), config=DetectionConfig(blending=False))
    pose, mask = tilted_plate_in_front_of_the_table()
    refined = recognizer.refine_pose(black_table_scene(0.6), 0, pose, mask)
    assert abs(refined[2, 3] - 0.6) < 0.002
    tilt = np.degrees(np.arccos(min(1.0, abs(refined[:3, 2] @ [0, 0, 1]))))
    assert tilt < 1.0


def test_a_model_standing_proud_of_where_the_camera_sees_the_table_is_seen_through():
    recognizer = Recognizer(plate_library(), config=DetectionConfig(blending=False))
    scene = replace(black_table_scene(0.6), table=Plane(np.array([0.0, 0.0, -1.0]), 0.6, 0))
    proud, resting = np.eye(4), np.eye(4)
    proud[2, 3] = 0.6 - 0.01        # 1 cm above the table: within the 2 cm depth tolerance
    resting[2, 3] = 0.6 - 0.003     # 3 mm: as close as the table's own noise allows
    assert recognizer.supported(scene, 0, proud) == 0.0
    assert recognizer.supported(scene, 0, resting) == 1.0
    # without the table only the depth is compared, and it agrees
    assert recognizer.supported(replace(scene, table=None), 0, proud) == 1.0


def test_far_away_a_model_point_must_stand_above_the_tables_noise_band_to_be_seen_through():
    recognizer = Recognizer(plate_library(), config=DetectionConfig(blending=False))
    # at 1.5 m what counts as table reaches 8.5 mm above the plane (0.004 + 0.002 z^2): a
    # thin object's low edge seen there is table, and its model 7.5 mm up no sign of seeing
    # through; 1.2 cm up is
    scene = replace(black_table_scene(1.5), table=Plane(np.array([0.0, 0.0, -1.0]), 1.5, 0))
    low, high = np.eye(4), np.eye(4)
    low[2, 3] = 1.5 - 0.0075
    high[2, 3] = 1.5 - 0.012
    assert recognizer.supported(scene, 0, low) == 1.0
    assert recognizer.supported(scene, 0, high) == 0.0


def box_library() -> ModelLibrary:
    """One object: a 10 x 6 x 4 cm box, its training cloud on all six faces."""
    cloud = box_surface(8000, 4).astype(np.float32)
    n = len(cloud)
    features = {name: FeatureModel(cloud, np.zeros((n, width), np.float32))
                for name, width in (("sift", 128), ("color", 3), ("shape", 60))}
    features["keypoint"] = FeatureModel(cloud[:10], np.zeros((10, 128), np.float32))
    box = ObjectModel("box", cloud, np.array([[0, 1, 2]], np.int32), cloud, features, 400,
                      0.13)
    return ModelLibrary([box], FeatureConfig())


def scene_of_points(points: np.ndarray) -> tuple[object, np.ndarray]:
    """Scene arrays whose first pixels hold ``points`` (the rest no depth), the table 0.6 m
    away facing the camera, and the mask of those pixels."""
    scene = black_table_scene(0.6)
    xyz = np.full_like(scene.xyz, np.nan)
    xyz.reshape(-1, 3)[: len(points)] = points
    mask = np.zeros(xyz.shape[:2], bool)
    mask.reshape(-1)[: len(points)] = True
    return replace(scene, xyz=xyz, table=Plane(np.array([0.0, 0.0, -1.0]), 0.6, 0)), mask


def test_a_model_explains_its_clusters_points_where_it_stands_and_not_an_imposters_shape():
    recognizer = Recognizer(box_library(), config=DetectionConfig(blending=False))
    pose = np.eye(4)
    pose[:3, 3] = (0.0, 0.0, 0.6 - 0.02)          # the box lying on the table
    rng = np.random.default_rng(5)
    seen = transform(pose, box_surface(1500, 6))
    seen = seen[seen[:, 2] < 0.58] + rng.normal(0, 0.001, (int((seen[:, 2] < 0.58).sum()), 3))
    # a neighbour the segmentation left in the cluster, 3 cm beside the box
    neighbour = np.column_stack([rng.uniform(0.08, 0.12, 400), rng.uniform(-0.03, 0.03, 400),
                                 np.full(400, 0.58)])
    # an imposter 4 cm taller than the box: its top stands over the box's footprint
    taller = np.column_stack([rng.uniform(-0.05, 0.05, 400), rng.uniform(-0.03, 0.03, 400),
                              np.full(400, 0.54)])
    scene, mask = scene_of_points(seen)
    assert recognizer.explained(scene, 0, pose, mask) > 0.97
    scene, mask = scene_of_points(np.vstack([seen, neighbour]))
    assert recognizer.explained(scene, 0, pose, mask) > 0.97
    # without the table there is no footprint, and the neighbour counts against the box
    assert recognizer.explained(replace(scene, table=None), 0, pose, mask) < 0.8
    scene, mask = scene_of_points(np.vstack([seen, taller]))
    assert recognizer.explained(scene, 0, pose, mask) < 0.8
    shifted = pose.copy()
    shifted[0, 3] += 0.015                         # a pose 1.5 cm off explains less
    scene, mask = scene_of_points(seen)
    assert recognizer.explained(scene, 0, shifted, mask) < 0.9
    assert recognizer.explained(scene, 0, pose, np.zeros_like(mask)) == 0.0


def test_the_consistency_check_drops_a_hypothesis_that_explains_too_little_of_its_cluster():
    from brass_recognition.recognizer import _Hypothesis

    pose = np.eye(4)
    pose[:3, 3] = (0.0, 0.0, 0.6 - 0.02)
    scene, mask = scene_of_points(transform(pose, box_surface(1500, 6)))
    hypothesis = _Hypothesis(0, pose, 1.0, 1.0, mask)
    for strict, kept in ((0.0, 1), (0.75, 1), (0.85, 0)):
        recognizer = Recognizer(box_library(), config=DetectionConfig(
            blending=False, explained_min_fraction=strict))
        recognizer.explained = lambda *args: 0.8  # type: ignore[method-assign]
        assert recognizer._explains(scene, hypothesis) == bool(kept)


def test_detection_hands_its_table_to_the_declarations(monkeypatch):
    # a cluster's declaration refines its pose and checks it against the scene's depth,
    # both of which need the table
    import brass

    from .test_recognition_errors import table_cloud

    seen: list[object] = []
    original = Recognizer._detect_clusters

    def spy(self, scene, *args):  # type: ignore[no-untyped-def]
        seen.append(scene.table)
        return original(self, scene, *args)

    monkeypatch.setattr(Recognizer, "_detect_clusters", spy)
    recognizer = Recognizer(plate_library(), config=DetectionConfig(blending=False))
    cloud = brass.PointCloud(table_cloud(), rgb=np.zeros((48, 64, 3), np.uint8), intrinsics=K,
                             gravity=[0.0, 0.0, 1.0])
    assert recognizer.detect(cloud) == []
    assert len(seen) == 1 and all(isinstance(table, Plane) for table in seen)
    for table in seen:                                     # the table 0.6 m away, normal up
        assert abs(table.distance(np.array([0.0, 0.0, 0.59])) - 0.01) < 1e-3


def test_a_refinement_the_observed_depth_agrees_with_less_is_not_taken(monkeypatch):
    import brass_recognition.recognizer as recognizer_module

    floating = np.eye(4)
    floating[2, 3] = 0.4                           # the camera sees the table through it
    monkeypatch.setattr(recognizer_module, "icp_to_cluster", lambda *args: floating)
    recognizer = Recognizer(plate_library(), config=DetectionConfig(blending=False))
    pose, mask = tilted_plate_in_front_of_the_table()
    assert recognizer.refine_pose(black_table_scene(0.6), 0, pose, mask) is pose


def test_a_pose_is_kept_as_it_was_where_the_cluster_has_too_few_points(monkeypatch):
    import brass_recognition.recognizer as recognizer_module

    def refused(*args: object) -> np.ndarray:
        raise AssertionError("ICP on 3 points")

    monkeypatch.setattr(recognizer_module, "icp_to_cluster", refused)
    recognizer = Recognizer(tiny_library(), config=DetectionConfig(blending=False))
    scene = black_table_scene(0.6)
    mask = np.zeros((48, 64), bool)
    mask[10, 10:13] = True
    pose = np.eye(4)
    pose[:3, 3] = (0.01, 0.02, 0.5)
    assert recognizer.refine_pose(scene, 0, pose, mask) is pose


def two_candidates(first_colour: float, second: list[float]) -> ClusterEvidence:
    """Object 0 with 20 RANSAC inliers and ``first_colour`` verified colour features,
    object 1 with 5 inliers and the SIFT, colour, shape verification scores ``second``;
    100 queries of each kind."""
    return ClusterEvidence(np.array([0, 1]),
                           np.array([[20.0, 0, first_colour, 0], [5.0, *second]]),
                           np.full(3, 100.0), 0.5, 0.5, np.ones(2))


def test_without_verification_the_ratio_test_alone_declares():
    verified = Recognizer(tiny_library(), config=DetectionConfig(blending=False))
    ratio_only = Recognizer(tiny_library(),
                            config=DetectionConfig(blending=False, verification=False))
    no_colour = two_candidates(0, [0, 0, 0])          # both fail the colour check
    outvoted = two_candidates(70, [50, 90, 50])       # object 1 first in every verification
    assert verified._rules(no_colour) is None
    assert verified._rules(outvoted) is None
    assert ratio_only._rules(no_colour) == (0, 20.0)
    assert ratio_only._rules(outvoted) == (0, 20.0)


def test_blending_without_verification_is_refused():
    library = tiny_library()
    library.blending = Blending({"plain": [0.0] * 5, "metafeatures": [0.0] * 40},
                                {"plain": 0.0, "metafeatures": 0.0})
    with pytest.raises(RecognitionInputError, match="verification is off"):
        Recognizer(library, config=DetectionConfig(blending=True, verification=False))


def test_scoring_a_cluster_records_the_seconds_of_each_stage():
    recognizer = Recognizer(tiny_library(), config=DetectionConfig(blending=False))
    rng = np.random.default_rng(7)
    texture = (rng.random((48, 64, 3)) * 255).astype(np.uint8)
    mask = np.zeros((48, 64), bool)
    mask[10:40, 15:50] = True
    times = StepTimes()
    recognizer.score_cluster(texture, table_cloud(0.6), mask, Camera.from_any(K), times=times)
    assert {"Feature extraction, SIFT", "Feature extraction, color",
            "Feature extraction, shape", "Metafeatures",
            "RANSAC pose estimation"} <= set(times.steps)
    assert all(seconds >= 0 for seconds in times.steps.values())


def _srgb(linear: np.ndarray) -> np.ndarray:
    encoded = np.where(linear <= 0.0031308, 12.92 * linear,
                       1.055 * np.power(linear, 1 / 2.4) - 0.055)
    return np.clip(np.rint(255 * encoded), 0, 255).astype(np.uint8)


def test_a_colour_in_a_quarter_or_twice_the_light_keeps_its_chromaticity():
    rng = np.random.default_rng(0)
    saturated = np.array([[0.6, 0.09, 0.08], [0.45, 0.4, 0.08], [0.1, 0.35, 0.08],
                          [0.08, 0.1, 0.5]])       # an apple, a banana, a cup, a marker
    linear = np.vstack([saturated, rng.uniform(0.08, 0.45, (200, 3))])
    config, eps = FeatureConfig(), DetectionConfig().epsilon_color
    base = color_of(_srgb(linear), config)
    for gain in (0.25, 2.0):
        lit = color_of(_srgb(gain * linear), config)
        # (the apple's red clips at twice the light, which moves it a little)
        assert np.linalg.norm(lit[:, 1:] - base[:, 1:], axis=1).max() < 0.5 * eps
        # plain L*a*b* moves a* and b* past the colour tolerance
        plain = [cv2.cvtColor(_srgb(g * linear)[None].astype(np.float32) / 255,
                              cv2.COLOR_RGB2Lab)[0] for g in (1.0, gain)]
        moved = np.linalg.norm(plain[1][:, 1:] - plain[0][:, 1:], axis=1)
        assert moved.max() > eps
        # only the (weighted) lightness tells the two lights apart
        assert np.abs(lit[:, 0] - base[:, 0]).mean() > 1.0


def test_colours_stay_apart_and_near_black_fades_to_grey():
    config = FeatureConfig()
    red, green, grey, black = color_of(np.array(
        [[200, 30, 30], [30, 160, 30], [128, 128, 128], [4, 0, 1]], np.uint8), config)
    eps = DetectionConfig().epsilon_color
    assert np.linalg.norm(red - green) > 5 * eps
    assert np.linalg.norm(red - grey) > 3 * eps
    # a pixel of sensor noise in the dark is not a saturated red
    assert np.linalg.norm(black[1:]) < eps


def test_poisson_surface_is_trimmed_to_where_the_views_saw_the_object():
    rng = np.random.default_rng(0)
    # a ball whose middle band no view saw (hidden, like the neck of a spoon under its
    # handle): Poisson closes the band with a surface nothing was seen on
    n = 8000
    polar = np.arccos(rng.uniform(-1.0, 1.0, n))
    polar = polar[np.abs(polar - np.pi / 2) > np.radians(16)]
    n = len(polar)
    azimuth = rng.uniform(0, 2 * np.pi, n)
    normals = np.stack([np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth),
                        np.cos(polar)], axis=1)
    cloud = MergedCloud(0.05 * normals, normals)
    config = TrainingConfig()
    tree = cKDTree(cloud.points)
    untrimmed, _ = poisson_mesh(cloud, replace(config, mesh_trim_m=np.inf))
    trimmed, triangles = poisson_mesh(cloud, config)
    assert tree.query(untrimmed)[0].max() > 2 * config.mesh_trim_m
    assert tree.query(trimmed)[0].max() <= config.mesh_trim_m
    assert len(triangles) > 0 and triangles.max() < len(trimmed)
