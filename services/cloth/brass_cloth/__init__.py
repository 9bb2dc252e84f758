"""The cloth library of Brass's two clothing services (chapter 3 of the source: Cusumano-
Towner et al., ICRA 2011): garment meshes from a type and three dimensions, the convex
strain-limited simulator (reference SDP and fast ADMM), silhouette contours, DTW, the
article dataset, and a simulated robot with its own cloth model for evaluation.

The reference SDP solver is ``brass_cloth.sdp_solver.ReferenceSolver`` (not imported here:
cvxpy takes a second to import and only the reference path needs it)."""

from .admm_solver import FastSolver
from .article import Article, ArticleSpec, build_article, scaled_spec
from .errors import ClothInputError, SimulationDidNotConverge
from .library import ArticleRecord, precompute, read_article, read_params, write_library
from .outlines import ClothingType
from .params import HmmParameters
from .simulation import Grasp, SimulationResult, make_grasp
from .strain import SIGMA, strain_operator

__all__ = ["SIGMA", "Article", "ArticleRecord", "ArticleSpec", "ClothInputError",
           "ClothingType", "FastSolver", "Grasp", "HmmParameters",
           "SimulationDidNotConverge", "SimulationResult", "build_article", "make_grasp",
           "precompute", "read_article", "read_params", "scaled_spec", "strain_operator",
           "write_library"]
