"""Build an article dataset from measured garments: ``python -m brass_cloth.build_library``.

    python -m brass_cloth.build_library OUT --article my_shirt t_shirt 0.46 0.62 0.20 \\
        --article my_pants pants 0.40 1.00 0.76 [--params fitted.json]
    brass dataset push OUT me/wardrobe

Each article is meshed (~300 triangles), its geodesics computed, every one-point grasp
simulated and the two-point grasps reachable from lowest-point regrasps simulated and
cached (a few seconds per article), in the layout ``library`` reads.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .article import ArticleSpec, build_article
from .errors import ClothInputError
from .library import fast_solver, precompute, write_library
from .outlines import parse_clothing_type
from .params import HmmParameters


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m brass_cloth.build_library",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("out", type=Path, help="folder to write the dataset into")
    parser.add_argument("--article", nargs=5, action="append", required=True,
                        metavar=("NAME", "TYPE", "D1", "D2", "D3"),
                        help="an article: name, clothing type and three dimensions (m)")
    parser.add_argument("--params", type=Path, help="HMM parameters (params.json) to ship")
    args = parser.parse_args(argv)
    try:
        params = HmmParameters.from_json(args.params.read_text()) if args.params \
            else HmmParameters()
        records = []
        for name, kind, *dims in args.article:
            spec = ArticleSpec(name, parse_clothing_type(kind),
                               (float(dims[0]), float(dims[1]), float(dims[2])))
            article = build_article(spec)
            records.append(precompute(article, fast_solver(article), params))
            print(f"{name}: {article.mesh.n_faces} triangles, "
                  f"{len(records[-1].pairs.pairs)} cached two-point grasps", flush=True)
    except (ClothInputError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    write_library(args.out, records, params)
    return 0


if __name__ == "__main__":
    sys.exit(main())
