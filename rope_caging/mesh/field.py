"""Stage 'field' (paper §III-A): approximate geodesic distance (AGD) from the ground.

The ground is every vertex within ``ground_tolerance`` of the lowest point along ``up``. Values
are shortest edge-path distances (multi-source Dijkstra on the mesh's edge graph) [m]: every
non-source vertex has a neighbour strictly closer to the ground (its Dijkstra predecessor), so the
field has no local minimum outside the sources. Ties are broken by (value, vertex index).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, dijkstra

from ..model.errors import ParameterError
from ..model.results import Field
from .surface import Surface


def ground_sources(surface: Surface, up: np.ndarray, tolerance: float) -> np.ndarray:
    """Vertices within ``tolerance`` [m] of the lowest point along ``up``."""
    h = surface.vertices @ unit(up)
    return np.flatnonzero(h <= h.min() + tolerance)


def unit(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64).reshape(3)
    if not np.isfinite(v).all() or not np.abs(v).max() > 0.0:
        raise ParameterError(f"up vector must be finite and non-zero, got {v.tolist()}")
    v = v / np.abs(v).max()  # scale first: the norm of huge or tiny components over/underflows
    return v / float(np.linalg.norm(v))


def up_or_z(v: np.ndarray) -> np.ndarray:
    """Unit up direction, with the zero vector meaning +z (the 'up' parameter's default for
    meshes, which have no table to take the normal of)."""
    v = np.asarray(v, dtype=np.float64).reshape(3)
    return np.array([0.0, 0.0, 1.0]) if not np.any(v) else unit(v)


def edge_graph(surface: Surface) -> sp.csr_matrix:
    e = surface.edges
    w = np.linalg.norm(surface.vertices[e[:, 0]] - surface.vertices[e[:, 1]], axis=1)
    n = surface.n_vertices
    g = sp.coo_matrix((np.concatenate([w, w]), (np.concatenate([e[:, 0], e[:, 1]]),
                                                np.concatenate([e[:, 1], e[:, 0]]))), shape=(n, n))
    return g.tocsr()


def compute_field(surface: Surface, up: np.ndarray, ground_tolerance: float) -> Field:
    """AGD field from the ground region, its total order and the ground's topology."""
    src = ground_sources(surface, up, ground_tolerance)
    graph = edge_graph(surface)
    values = dijkstra(graph, directed=False, indices=src, min_only=True)
    values[src] = 0.0
    order = np.empty(len(values), dtype=np.int64)
    order[np.lexsort((np.arange(len(values)), values))] = np.arange(len(values))
    regions, euler = ground_topology(surface, src)
    return Field(values=values, sources=src, ground_regions=regions, ground_euler=euler, order=order)


def ground_topology(surface: Surface, sources: np.ndarray) -> tuple[int, int]:
    """(components, Euler characteristic V - E + F) of the subcomplex spanned by the sources."""
    is_src = np.zeros(surface.n_vertices, dtype=bool)
    is_src[sources] = True
    e_in = is_src[surface.edges].all(axis=1)
    f_in = is_src[surface.faces].all(axis=1)
    euler = int(len(sources) - e_in.sum() + f_in.sum())
    e = surface.edges[e_in]
    n = surface.n_vertices
    g = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    _, labels = connected_components(g, directed=False)
    return int(len(np.unique(labels[sources]))), euler
