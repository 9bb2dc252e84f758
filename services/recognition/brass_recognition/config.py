"""Every parameter of training and detection, with the source's values where it gives them
(Section 2.2: 0.5 cm voxel grid, 15 px mask border, 20 px query stride, r_NN = 1.5)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any

# the DetectionConfig fields only declaring (Recognizer.decide) and the scene consistency
# check read: sweeping them leaves what a sweep remembers (sweep.py: segmentation, cluster
# scores, refined poses, a pose's support, the share of a cluster a pose explains, the
# unexplained pixels of a set of accepted objects) valid, and a calibration chooses them
DECISION_ONLY = frozenset({"blend_threshold", "ratio_color", "ratio_nn",
                           "consistency_min_fraction", "explained_min_fraction"})


@dataclass(frozen=True)
class FeatureConfig:
    """How descriptors are computed; training and detection must agree on it, so it is
    stored with the models."""

    sift_cell_m: float = 0.011        # SIFT spatial bin in metres (4x4 bins per descriptor)
    sift_min_contrast: float = 0.004  # below this gradient energy a SIFT window is textureless
    # L* counts a quarter: twice the light takes a mid grey's L* from 50 to 66, 4 once
    # weighted (a* and b* are read at a fixed luminance, features.color_of: they stay)
    color_lightness_weight: float = 0.25
    color_dark_luminance: float = 0.01   # linear luminance below which a* and b* fade to grey
    shape_bins_r: int = 5
    shape_bins_theta: int = 12
    shape_radius_m: float = 0.06      # the shape context reaches this far on the object
    shape_edge_step_px: int = 3       # edge points are thinned to one per this many pixels

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> FeatureConfig:
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in known})


@dataclass(frozen=True)
class TrainingConfig:
    """Per-object training. ``pixel_stride`` is the resolution knob: 1 computes dense
    descriptors at every masked pixel (the source), larger values train faster."""

    pixel_stride: int = 1
    voxel_m: float = 0.005
    mask_border_px: int = 15
    poisson_depth: int = 8
    # mesh vertices further than this from the merged cloud are cut: Poisson spans gaps with
    # surface no view saw (a web between a spoon's neck and bowl, between fork tines), and
    # features projected onto it carry the colour of the table seen through the gap (39 %
    # of the spoon's colour points lay more than 3 mm from its training cloud)
    mesh_trim_m: float = 0.004
    merge_voxel_m: float = 0.003
    cluster_eps_m: float = 0.01
    table_distance_m: float = 0.006
    features: FeatureConfig = FeatureConfig()

    def with_resolution(self, resolution: int) -> TrainingConfig:
        return replace(self, pixel_stride=max(1, int(resolution)))


@dataclass(frozen=True)
class DetectionConfig:
    """Per-scene detection (Section 2.2.4)."""

    # pixels at 640 wide, like every pixel size here; at 5 px a marker or a lemon got 10-30
    # SIFT queries, too few for its RANSAC score to clear a wrong object's
    query_stride_px: int = 3
    color_stride_px: int = 6
    plane_distance_m: float = 0.008
    plane_iterations: int = 200
    gravity_max_angle_deg: float = 25.0
    # points closer to the table than min_height_m + height_noise_per_m2 * depth^2 are the
    # table; measured on the benchmark's Kinect-like depth the table's height noise is about
    # 2 mm at 1 m, and the old 8 mm + 6 mm/m^2 cut every marker and pair of scissors lying
    # flat (1.5 cm tall) to below a cluster's worth of points
    min_height_m: float = 0.004
    height_noise_per_m2: float = 0.002
    max_height_m: float = 0.5
    cluster_gap_m: float = 0.012      # neighbouring pixels further apart start a new cluster
    # the smallest cluster that can be declared: min_inliers RANSAC inliers need that many
    # textured queries, one per query_stride_px^2 pixels (5 x 9 = 45 px); at 150 px, objects
    # mostly hidden behind others (130-149 px seen) were never scored
    min_cluster_points: int = 50
    mask_border_px: int = 15
    # a query window counts as textured at this share of the models' sift_min_contrast: a
    # scene lit more dimly than the training views (the benchmark's gain 0.7 and ambient
    # 0.2) left an untextured cup 17 textured queries of ~500 at the full threshold, and
    # with them no SIFT correspondences; at half it kept 138 correspondences
    query_contrast_share: float = 0.5
    knn: int = 24                     # descriptor neighbours over the whole library
    max_match_distance: float = 0.7   # SIFT correspondences further apart are not used
    max_candidates: int = 12          # objects that get RANSAC, by correspondence count
    ransac_iterations: int = 400
    epsilon_3d_m: float = 0.01
    ratio_nn: float = 1.5
    epsilon_sift: float = 0.6
    epsilon_color: float = 14.0
    epsilon_shape: float = 0.25
    ratio_color: float = 0.6
    min_inliers: int = 5
    # poses that stand candidate objects on the table as on the turntable (resting.py), and
    # this many more candidates by colour alone, for objects with no SIFT pose
    resting_poses: bool = True
    colour_candidates: int = 3
    colour_candidate_share: float = 0.6  # of the cluster's colours the object must have
    use_shape: bool = True
    # off: no pose-based verification scores, declared by s^NN and the ratio test alone
    # (Table 2.6); blending needs them
    verification: bool = True
    blending: bool = True
    metafeatures: bool = True
    blend_threshold: float | None = None  # None: the threshold stored with the models
    undersegmentation: bool = True
    scene_consistency: bool = True
    consistency_min_fraction: float = 0.5
    # a declared pose is refined by ICP onto its cluster's points (kept where the observed
    # depth agrees with it at least as well): RANSAC's 3-point poses of small or thin
    # objects were often a few millimetres off, enough for the consistency check to drop a
    # fully visible marker (0.43 of its points agreeing before, 0.96 after)
    refine_pose: bool = True
    icp_iterations: int = 20
    icp_max_points: int = 1000        # the cluster's points strided by len // this (< 2x)
    icp_start_m: float = 0.02
    icp_end_m: float = 0.006
    consistency_tolerance: float = 0.02   # m: observed depth this close to the model agrees
    # a model point this high above the table (or above the table's noise band there, if
    # higher), where the camera sees the table, is seen through: at the 2 cm depth
    # tolerance a large marker's model laid over the thinner small marker had 0.98 of its
    # points agreeing, 0.68 with this (true markers 0.89-0.98)
    consistency_table_height_m: float = 0.006
    one_per_instance: bool = True     # each library model is one physical object
    # a cluster's declared object whose pose the observed depth contradicts leaves its
    # candidates, and the best of the rest may be declared instead (with the explained
    # check on), up to this many declarations per cluster: a wrong object's pose that won
    # every "ranked first" metafeature (a clamp's 39 SIFT verifications against a glue
    # stick's 29) hid the right object, whose pose the depth fully supports
    declarations_per_cluster: int = 3
    # the other way round: of the declared object's cluster points where its posed model
    # stands (the model's footprint on the table dilated by explained_footprint_m), the
    # share within explained_distance_m of the model's surface must reach this. An imposter
    # taken for a library object leaves its own shape unexplained (an orange cup declared
    # as the orange: 0.80-0.83 of its points, a glue stick as a clamp 0.81-0.87; of ~690
    # true detections on the benchmark's scenes all but 3 explain >= 0.94); 0 turns it off.
    # At 8 mm instead of 5 the imposters reached 0.84-1.00
    explained_min_fraction: float = 0.9
    explained_distance_m: float = 0.005
    explained_footprint_m: float = 0.01
    keypoint_queries: bool = False    # sparse SIFT keypoints instead of the dense grid
    keypoint_models: bool = False     # match against the sparse keypoint models
    seed: int = 0

    def pixels(self, value: int, width: int) -> int:
        """A pixel distance given for 640-pixel-wide images, at ``width``."""
        return max(1, round(value * width / 640))
