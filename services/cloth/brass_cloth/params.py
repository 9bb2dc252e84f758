"""The parameters of the source's HMM (section 3.2.2): λ of the lowest-point soft-max, μ and
σ_h of the height observation, f and d of the DTW-cost distribution, plus the two protocol
constants this implementation fixes. They are "estimated from data" (maximum likelihood on
training runs, ``brass_cloth_disambiguation.fit``) and travel in the article dataset
(``params.json``), so a service uses the parameters of the articles it is given.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from typing import Any

from .errors import ClothInputError

#: The robot holds its grippers this fraction of the last measured height apart (the
#: source: "separated by a distance of roughly h_{t−1}"; exactly h would pull the cloth taut
#: along one line, and any measurement noise above would make the grasp infeasible).
GRIPPER_SEPARATION_RATIO = 0.9


@dataclass(frozen=True)
class HmmParameters:
    """Defaults: the maximum-likelihood fit on 12 simulated-robot runs of two training
    articles that are in no benchmark (``bench/disambiguation.py`` refits them per run)."""

    lam: float = 76.0          # 1/m, P(v_j lowest | v_i held) ∝ exp(λ d_ij)
    mu: float = -0.014         # m, mean of measured − simulated height
    sigma_h: float = 0.017     # m
    f: float = 0.80            # DTW cost below which all costs are equally likely
    d: float = 4.3             # decay of the DTW-cost density above f
    separation_ratio: float = GRIPPER_SEPARATION_RATIO
    tracked_pairs: int = 15    # two-point grasp states tracked per article (the source: ~15)

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2)

    @classmethod
    def from_json(cls, text: str, where: str = "params.json") -> HmmParameters:
        try:
            raw: dict[str, Any] = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ClothInputError(f"{where}: not JSON ({exc})") from None
        known = {f.name for f in fields(cls)}
        unknown = set(raw) - known
        if unknown:
            raise ClothInputError(f"{where}: unknown parameter(s) {sorted(unknown)}")
        params = cls(**raw)
        for name in ("sigma_h", "f", "d", "separation_ratio"):
            if not getattr(params, name) > 0:
                raise ClothInputError(f"{where}: {name} must be > 0")
        return params
