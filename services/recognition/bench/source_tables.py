"""The source's results (Chapter 2, Tables 2.3-2.5): (method, (precision, recall, F-score))
on the Willow and Challenge data, printed beside ours."""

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
