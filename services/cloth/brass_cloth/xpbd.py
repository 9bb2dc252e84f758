"""The simulated robot's cloth model, deliberately not the HMM's convex simulator: extended
position-based dynamics (Macklin et al., "XPBD", 2016, with the small-steps scheme of
Macklin et al. 2019) on the article mesh, with

* stretch: a distance constraint per mesh edge (nearly inextensible, compliance 1e-8);
* bending: a distance constraint across every pair of adjacent triangles (compliance 1e-5),
  which also keeps the two layers of a two-sided mesh together along the rim;
* air drag (velocity damping) and gravity; grasped vertices are kinematic;
* optional "sticks": zero-length constraints between two far-apart vertices, the friction
  that holds a flap folded over itself (the source's Figure 3.9).

Constraints are solved Jacobi-style (averaged per vertex), vectorised with numpy.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .mesh import ClothMesh, edges_of

GRAVITY = np.array([0.0, 0.0, -9.81])


@dataclass(frozen=True)
class XpbdSettings:
    stretch_compliance: float = 1e-8
    bend_compliance: float = 1e-5
    damping: float = 2.0        # 1/s, air drag
    substeps: int = 20
    frame: float = 1 / 60
    relaxation: float = 1.5


@dataclass
class XpbdCloth:
    mesh: ClothMesh
    settings: XpbdSettings = field(default_factory=XpbdSettings)

    def __post_init__(self) -> None:
        edges = edges_of(self.mesh.faces)
        bends = _bend_pairs(self.mesh.faces)
        rest = self.mesh.vertices
        self.pairs = np.vstack([edges, bends])
        self.rest_lengths = np.linalg.norm(rest[self.pairs[:, 0]] - rest[self.pairs[:, 1]],
                                           axis=1)
        self.compliance = np.concatenate([
            np.full(len(edges), self.settings.stretch_compliance),
            np.full(len(bends), self.settings.bend_compliance)])
        self.inv_mass = np.ones(self.mesh.n_vertices)

    def settle(self, positions: np.ndarray, pinned: dict[int, np.ndarray], seconds: float,
               sticks: list[tuple[int, int]] | None = None) -> np.ndarray:
        """Run the dynamics from ``positions`` at rest for ``seconds`` with ``pinned``
        vertices held, and return the final positions."""
        s = self.settings
        pairs, lengths, compliance = self.pairs, self.rest_lengths, self.compliance
        if sticks:
            pairs = np.vstack([pairs, np.array(sticks)])
            lengths = np.concatenate([lengths, np.zeros(len(sticks))])
            compliance = np.concatenate([compliance, np.full(len(sticks), 1e-7)])
        w = self.inv_mass.copy()
        held = np.array(list(pinned), dtype=int)
        w[held] = 0.0
        x = positions.copy()
        x[held] = np.array(list(pinned.values()))
        v = np.zeros_like(x)
        dt = s.frame / s.substeps
        alpha = compliance / dt ** 2
        i, j = pairs[:, 0], pairs[:, 1]
        wi, wj = w[i], w[j]
        wsum = wi + wj
        active = wsum > 0
        counts = np.bincount(np.concatenate([i[active & (wi > 0)], j[active & (wj > 0)]]),
                             minlength=len(x)).astype(float)
        counts = np.maximum(counts, 1.0)[:, None]
        drag = np.exp(-s.damping * dt)
        for _ in range(round(seconds / dt)):
            v = v * drag + GRAVITY * dt * (w > 0)[:, None]
            previous = x.copy()
            x = x + v * dt
            d = x[i] - x[j]
            dist = np.linalg.norm(d, axis=1)
            c = dist - lengths
            lam = -c / (wsum + alpha + 1e-12) * active
            n = d / np.maximum(dist, 1e-9)[:, None]
            push = (lam * wi)[:, None] * n
            pull = (lam * wj)[:, None] * n
            corr = np.column_stack([
                np.bincount(i, push[:, k], len(x)) - np.bincount(j, pull[:, k], len(x))
                for k in range(3)])
            x = x + s.relaxation * corr / counts
            v = (x - previous) / dt
        return x


def _bend_pairs(faces: np.ndarray) -> np.ndarray:
    """For each edge shared by two faces, the two vertices opposite it."""
    opposite: dict[tuple[int, int], list[int]] = {}
    for a, b, c in faces.tolist():
        for u, v, o in ((a, b, c), (b, c, a), (c, a, b)):
            opposite.setdefault((min(u, v), max(u, v)), []).append(o)
    pairs = [(o[0], o[1]) for o in opposite.values() if len(o) == 2 and o[0] != o[1]]
    return np.array(pairs, dtype=np.int64).reshape(-1, 2)
