"""The deformation gradient of every triangle as one sparse linear map, and the projection
onto the strain limit (section 3.2.3 of the source, after Wang et al.'s isotropic strain
limiting: "max SingularValue(F_e(X)) ≤ σ", σ = 1.03).

For a triangle (a, b, c) with rest edge matrix D (2×2, in the triangle's own rest frame),
``F_e = [x_b − x_a, x_c − x_a] D⁻¹`` is 3×2 and linear in the vertex positions X (N×3).
Stacking ``F_eᵀ`` for all triangles gives ``Bᵀ X`` with B sparse N×2E, so both solvers and
the checks share one operator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

#: The source's extensibility ("We found that σ = 1.03 works well").
SIGMA = 1.03


@dataclass(frozen=True)
class StrainOperator:
    """``Bt @ X`` stacks the 2×3 blocks ``F_eᵀ``; ``areas`` are the rest triangle areas."""

    Bt: sp.csr_matrix
    areas: np.ndarray
    n_vertices: int

    @property
    def n_faces(self) -> int:
        return len(self.areas)

    def gradients(self, positions: np.ndarray) -> np.ndarray:
        """F_eᵀ for every triangle, E×2×3."""
        return np.asarray(self.Bt @ positions).reshape(self.n_faces, 2, -1)

    def max_singular_values(self, positions: np.ndarray) -> np.ndarray:
        return np.sqrt(largest_gram_eigenvalues(self.gradients(positions)))


def rest_frames(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """D for each triangle: its rest edges in an orthonormal frame of its own plane (E×2×2)."""
    p = vertices[faces]
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    t1 = e1 / np.linalg.norm(e1, axis=1, keepdims=True)
    normal = np.cross(e1, e2)
    t2 = np.cross(normal / np.linalg.norm(normal, axis=1, keepdims=True), t1)
    D = np.empty((len(faces), 2, 2))
    D[:, 0, 0] = (e1 * t1).sum(1)
    D[:, 1, 0] = 0.0
    D[:, 0, 1] = (e2 * t1).sum(1)
    D[:, 1, 1] = (e2 * t2).sum(1)
    return D


def strain_operator(vertices: np.ndarray, faces: np.ndarray) -> StrainOperator:
    D = rest_frames(vertices, faces)
    Dinv = np.linalg.inv(D)
    n, m = len(vertices), len(faces)
    # F_eᵀ = D⁻ᵀ [x_b − x_a, x_c − x_a]ᵀ: row k of F_eᵀ = Σ_j Dinv[j, k] (x_{j+1} − x_a).
    rows, cols, vals = [], [], []
    for k in range(2):
        row = 2 * np.arange(m) + k
        wb, wc = Dinv[:, 0, k], Dinv[:, 1, k]
        rows += [row, row, row]
        cols += [faces[:, 1], faces[:, 2], faces[:, 0]]
        vals += [wb, wc, -(wb + wc)]
    Bt = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                       shape=(2 * m, n))
    areas = 0.5 * np.abs(np.linalg.det(D))
    return StrainOperator(Bt, areas, n)


def largest_gram_eigenvalues(Ft: np.ndarray) -> np.ndarray:
    """Largest eigenvalue of F_eᵀ F_e... of the 2×2 Gram matrices Ftᵢ Ftᵢᵀ (= σ_max²)."""
    a = (Ft[:, 0] * Ft[:, 0]).sum(-1)
    b = (Ft[:, 0] * Ft[:, 1]).sum(-1)
    c = (Ft[:, 1] * Ft[:, 1]).sum(-1)
    half_trace = 0.5 * (a + c)
    root = np.sqrt(np.maximum(0.25 * (a - c) ** 2 + b * b, 0.0))
    return np.asarray(half_trace + root)


def project_strain(Ft: np.ndarray, sigma: float) -> np.ndarray:
    """The nearest (Frobenius) blocks with every singular value ≤ σ (E×2×k in, same out)."""
    out = np.empty_like(Ft)
    project_rows(Ft[:, 0], Ft[:, 1], sigma, out[:, 0], out[:, 1])
    return out


def project_rows(r0: np.ndarray, r1: np.ndarray, sigma: float, out0: np.ndarray,
                 out1: np.ndarray) -> None:
    """``project_strain`` on blocks given as their two rows (E×k each), written to out0/out1.

    Closed form through the 2×2 Gram matrix G = Ft Ftᵀ with eigenvalues λ₁ ≥ λ₂ (= s²): the
    projection is M Ft with M = f₂ I + (f₁ − f₂)(G − λ₂ I)/(λ₁ − λ₂), fᵢ = min(1, σ/sᵢ)
    (the fraction is the projector onto the first eigenvector), so no SVD per block.
    """
    a = np.einsum("ij,ij->i", r0, r0)
    b = np.einsum("ij,ij->i", r0, r1)
    c = np.einsum("ij,ij->i", r1, r1)
    half_trace = 0.5 * (a + c)
    root = np.sqrt(0.25 * (a - c) ** 2 + b * b)
    l2 = np.maximum(half_trace - root, 0.0)
    f1 = np.minimum(1.0, sigma / np.sqrt(np.maximum(half_trace + root, 1e-300)))
    f2 = np.minimum(1.0, sigma / np.sqrt(np.maximum(l2, 1e-300)))
    gap = 2 * root
    k = np.divide(f1 - f2, gap, out=np.zeros_like(gap), where=gap > 1e-15)
    m00 = (f2 + k * (a - l2))[:, None]
    m01 = (k * b)[:, None]
    m11 = (f2 + k * (c - l2))[:, None]
    r0c, r1c = r0.copy() if r0 is out0 or r0 is out1 else r0, r1
    np.multiply(m00, r0c, out=out0)
    out0 += m01 * r1c
    np.multiply(m01, r0c, out=out1)
    out1 += m11 * r1c
