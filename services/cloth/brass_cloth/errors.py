"""The cloth library's errors (both are 422s: the input names what cannot be used).

    brass.ValidationError (422)
    ├── ClothInputError            an article, mesh, grasp or contour that cannot be used
    └── SimulationDidNotConverge   a solver that did not reach a feasible optimum (for
                                   example grippers farther apart than the cloth can reach)

A solver never returns a configuration it did not certify: it raises the second instead.
"""

from __future__ import annotations

from brass import ValidationError


class ClothInputError(ValidationError):
    """An input the cloth library cannot use; the message names the input."""


class SimulationDidNotConverge(ValidationError):
    """The simulator did not certify an optimum; the message says which grasp and why."""
