"""The source's results (Chapter 2, Tables 2.3-2.9), printed beside ours: Tables 2.3-2.5 as
(method, (precision, recall, F-score)) on the Willow and Challenge data, the sparse/dense
and keypoint-blending ablations (2.6, 2.7) and the timing breakdowns (2.8, 2.9)."""

from __future__ import annotations

SOURCE_TABLES: dict[str, list[tuple[str, tuple[float, float, float]]]] = {
    "2.3": [("Tang et al.", (0.9672, 0.9744, 0.9710)),
            ("Bo et al.", (0.9744, 1.000, 0.9870)),
            ("Ours [no blending]", (0.9976, 0.9976, 0.9980)),
            ("Ours [blending]", (1.0000, 1.0000, 1.000))],
    "2.4": [("Tang et al.", (0.9873, 0.9023, 0.9429)),
            ("Aldoma et al.", (0.9977, 0.9977, 0.9977)),
            ("Ours [no blending]", (1.0000, 0.9931, 0.9965)),
            ("Ours [blending]", (1.0000, 0.9977, 0.9988)),
            ("Ours [blending+mf]", (0.9954, 0.9885, 0.9919))],
    "2.5": [("Tang et al.", (0.8875, 0.6479, 0.7490)),
            ("Aldoma et al.", (0.9430, 0.7086, 0.8092)),
            ("Ours [no blending]", (0.9976, 0.8311, 0.9062)),
            ("Ours [blending]", (0.9683, 0.8827, 0.9235)),
            ("Ours [blending+mf]", (0.9828, 0.8778, 0.9273))],
}

# Table 2.6: sparse (SIFT keypoint) vs dense models and queries, RANSAC scores and the
# ratio test only: (model, query, dataset) -> (precision, recall, F-score)
SOURCE_SPARSE_DENSE: dict[tuple[str, str, str], tuple[float, float, float]] = {
    ("sparse", "sparse", "Challenge"): (0.9894, 0.8614, 0.9210),
    ("sparse", "sparse", "Willow"): (0.9453, 0.5412, 0.6883),
    ("sparse", "dense", "Challenge"): (0.9879, 0.9401, 0.9634),
    ("sparse", "dense", "Willow"): (0.9279, 0.7199, 0.8108),
    ("dense", "sparse", "Challenge"): (0.9975, 0.9171, 0.9556),
    ("dense", "sparse", "Willow"): (0.9432, 0.5915, 0.7271),
    ("dense", "dense", "Challenge"): (1.0000, 0.9931, 0.9965),
    ("dense", "dense", "Willow"): (0.9382, 0.8397, 0.8862),
}

# Table 2.7: keypoints at test time (dense models) with blending: (dataset, variant) -> PRF;
# the "" rows are Table 2.6's dense-model, sparse-query rows
SOURCE_KEYPOINT_BLENDING: dict[tuple[str, str], tuple[float, float, float]] = {
    ("Challenge", ""): (0.9975, 0.9171, 0.9556),
    ("Challenge", "blending"): (0.9881, 0.9585, 0.9731),
    ("Challenge", "blending+mf"): (0.9905, 0.9585, 0.9742),
    ("Willow", ""): (0.9432, 0.5915, 0.7271),
    ("Willow", "blending"): (0.9508, 0.7604, 0.8451),
    ("Willow", "blending+mf"): (0.9475, 0.7654, 0.8468),
}

# Table 2.8: average seconds per object of each training step (4-core i7, 35 objects); the
# blending weights took "roughly 75 seconds" on 10,000 generated examples (Section 2.3.7)
SOURCE_TRAINING_SECONDS: list[tuple[str, float]] = [
    ("Extracting + merging clouds", 23.3),
    ("Mesh construction", 1.1),
    ("Feature extraction, SIFT", 128.1),
    ("Feature extraction, shape", 132.7),
    ("Feature extraction, color", 10.1),
    ("Model + k-d tree construction", 56.6),
]
SOURCE_TRAINING_TOTAL = 351.9
SOURCE_BLENDING_SECONDS, SOURCE_BLENDING_EXAMPLES = 75.0, 10_000

# Table 2.9: seconds per scene of each test step, averaged over the Challenge test set
SOURCE_TEST_SECONDS: list[tuple[str, float]] = [
    ("Segmentation", 5.4),
    ("Feature extraction, SIFT", 5.1),
    ("Feature extraction, shape", 5.4),
    ("Feature extraction, color", 0.3),
    ("RANSAC pose estimation", 13.9),
    ("Verification score, SIFT", 3.8),
    ("Verification score, shape", 0.4),
    ("Verification score, color", 3.7),
]
SOURCE_TEST_TOTAL = 38.1
