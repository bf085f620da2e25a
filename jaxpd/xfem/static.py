"""Sparse static solves of small XFE problems (host side, scipy): a verification tool only.

Global dof numbering: standard dof ``c * n_nodes + node``, then enriched row ``r`` component ``c`` at
``2 n_nodes + 2 r + c``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from jaxpd.xfem.enrichment import Enrichment


class StaticSolution(NamedTuple):
    """``u`` (2, ny, nx) and ``a`` (capacity, 2) (m); ``reaction`` (2, ny, nx) (N) = K d − loads, standard dofs."""

    u: np.ndarray
    a: np.ndarray
    reaction: np.ndarray


def _triplets(dofs: np.ndarray, k: np.ndarray, valid: np.ndarray):
    rows = np.broadcast_to(dofs[:, :, None], k.shape)
    cols = np.broadcast_to(dofs[:, None, :], k.shape)
    keep = valid[:, :, None] & valid[:, None, :]
    return rows[keep], cols[keep], k[keep]


def assemble_stiffness(k_e, enrichment: Enrichment) -> sp.csr_matrix:
    """Global stiffness (N/m), shape (2 n_nodes + 2 capacity)², of the standard elements of
    ``enrichment.standard_mask`` (element matrix ``k_e`` (8, 8)) and the enriched blocks."""
    ny, nx = enrichment.shape
    n_nodes, cap = ny * nx, enrichment.capacity
    jj, ii = np.nonzero(np.asarray(enrichment.standard_mask))
    corners = np.stack([jj * nx + ii, jj * nx + ii + 1, (jj + 1) * nx + ii + 1, (jj + 1) * nx + ii], axis=1)
    k_std = np.broadcast_to(np.asarray(k_e, float), (len(jj), 8, 8))
    parts = [_triplets(_dofs(corners, np.zeros((len(jj), 0), int), n_nodes), k_std, np.ones((len(jj), 8), bool))]
    for block in enrichment.blocks:
        nodes, rows = np.asarray(block.nodes), np.asarray(block.rows)
        valid = np.repeat(np.concatenate([nodes < n_nodes, rows < cap], axis=1), 2, axis=1)
        parts.append(_triplets(_dofs(nodes, rows, n_nodes), np.asarray(block.stiffness, float), valid))
    r, c, v = (np.concatenate(x) for x in zip(*parts))
    n = 2 * (n_nodes + cap)
    return sp.coo_matrix((v, (r, c)), shape=(n, n)).tocsr()


def _dofs(nodes: np.ndarray, rows: np.ndarray, n_nodes: int) -> np.ndarray:
    """Global dofs (n_e, W) of element dofs ``2 s + c``."""
    std = np.stack([nodes, nodes + n_nodes], axis=-1)
    enr = np.stack([2 * n_nodes + 2 * rows, 2 * n_nodes + 2 * rows + 1], axis=-1)
    return np.concatenate([std, enr], axis=1).reshape(len(nodes), 2 * (nodes.shape[1] + rows.shape[1]))


def solve_static(
    k_e,
    enrichment: Enrichment,
    fixed: np.ndarray,
    values: np.ndarray,
    loads: np.ndarray,
    fixed_rows: np.ndarray | None = None,
) -> StaticSolution:
    """Solve K d = F with prescribed standard dofs.

    **Arguments**

    - ``k_e``: standard element stiffness (8, 8) (N/m); ``enrichment``: the enriched discretisation.
    - ``fixed`` (2, ny, nx) bool and ``values`` (2, ny, nx) (m): Dirichlet conditions.
    - ``loads`` (2, ny, nx) (N): nodal forces on the standard dofs.
    - ``fixed_rows``: optional (capacity,) bool, enriched-dof rows held at zero (e.g. the rows of
      nodes on a Dirichlet boundary, so that the boundary displacement is exactly the prescribed one).

    Dofs without stiffness (nodes outside the region, padded rows) are held at zero.
    """
    K = assemble_stiffness(k_e, enrichment)
    ny, nx = enrichment.shape
    n_std = 2 * ny * nx
    d = np.zeros(K.shape[0])
    d[:n_std] = np.where(fixed, values, 0.0).ravel()
    F = np.zeros(K.shape[0])
    F[:n_std] = np.asarray(loads, float).ravel()
    held = np.zeros(K.shape[0], bool)
    held[:n_std] = np.asarray(fixed, bool).ravel()
    if fixed_rows is not None:
        held[n_std:] = np.repeat(np.asarray(fixed_rows, bool), 2)
    held |= K.diagonal() == 0
    free = ~held
    rhs = F[free] - K[free][:, held] @ d[held]
    d[free] = spla.spsolve(K[free][:, free].tocsc(), rhs)
    reaction = (K @ d - F)[:n_std].reshape(2, ny, nx)
    return StaticSolution(u=d[:n_std].reshape(2, ny, nx), a=d[n_std:].reshape(-1, 2), reaction=reaction)
