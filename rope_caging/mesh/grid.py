"""A uniform grid over a mesh's faces, for segment-surface intersection queries (the pushes of
cage/linking.py). Built once per surface: :attr:`rope_caging.mesh.surface.Surface.face_grid`."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit


@dataclass(frozen=True)
class FaceGrid:
    """Cells of side ``cell`` [m] from ``origin`` [m], ``dims`` cells per axis; the faces
    overlapping cell (a * dims[1] + b) * dims[2] + c are ``ids[ptr[k]:ptr[k+1]]``."""

    origin: np.ndarray
    cell: float
    dims: np.ndarray
    ptr: np.ndarray
    ids: np.ndarray


def face_grid(V: np.ndarray, F: np.ndarray, mean_edge_length: float) -> FaceGrid:
    """The grid of the mesh (V [m], F), about 2 mean edge lengths per cell and at most ~2 cells
    per face on average."""
    vlo, vhi = V.min(axis=0), V.max(axis=0)
    pad = 1e-9 * float((vhi - vlo).max() or 1.0)
    origin = vlo - pad
    ext = vhi - vlo + 2 * pad
    cell = max(2.0 * mean_edge_length, float(np.prod(ext) / (2.0 * len(F))) ** (1 / 3))
    dims = (np.floor(ext / cell) + 1).astype(np.int64)
    ptr, ids = _grid_build(V, F, origin, cell, dims)
    return FaceGrid(origin, float(cell), dims, ptr, ids)


@njit(cache=True)
def _grid_build(V, F, origin, cell, dims):
    """Faces per cell (a dense CSR over all cells, counting sort): ptr (cells + 1,), ids."""
    ncell = dims[0] * dims[1] * dims[2]
    ptr = np.zeros(ncell + 1, dtype=np.int64)
    nf = len(F)
    rng = np.empty((nf, 6), dtype=np.int64)
    for f in range(nf):
        for k in range(3):
            a = V[F[f, 0], k]
            b = V[F[f, 1], k]
            c = V[F[f, 2], k]
            rng[f, 2 * k] = int((min(a, b, c) - origin[k]) / cell)
            rng[f, 2 * k + 1] = int((max(a, b, c) - origin[k]) / cell)
        for a in range(rng[f, 0], rng[f, 1] + 1):
            for b in range(rng[f, 2], rng[f, 3] + 1):
                for c in range(rng[f, 4], rng[f, 5] + 1):
                    ptr[(a * dims[1] + b) * dims[2] + c + 1] += 1
    for i in range(ncell):
        ptr[i + 1] += ptr[i]
    fill = ptr[:-1].copy()
    ids = np.empty(ptr[ncell], dtype=np.int64)
    for f in range(nf):
        for a in range(rng[f, 0], rng[f, 1] + 1):
            for b in range(rng[f, 2], rng[f, 3] + 1):
                for c in range(rng[f, 4], rng[f, 5] + 1):
                    key = (a * dims[1] + b) * dims[2] + c
                    ids[fill[key]] = f
                    fill[key] += 1
    return ptr, ids
