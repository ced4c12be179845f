"""Stage 'cage' (DESIGN §6): classify certified rings into cages, with how much each one holds.

For every certified, merged ring this stage decides

- **linked?** A ring linked with the solid (a non-zero linking number with the solid's H1 basis,
  ``rope_caging.cage.linking``) is a *topological* cage. A separating ring bounds a piece of the surface,
  so pushed outward it bounds in the complement: it is never linked and needs no linking test.
- **families**: rings of one kind and linking class, lengths within 2 % of each other, chained
  by neighbours closer than a few isovalue steps, are one family (linked rings of one class and
  length: wherever they lie, they go around the same handle). One representative is reported:
  where a rope rests (stable, else neutral), then the shortest; the others are
  ``duplicate_family``; ``family_extent`` is the spread of the family's centres [m].
- **stable?** The shortest few members of each family are pushed sideways along the surface by
  ``cage.perturbation`` mean edge lengths on both sides (the loops of the isocurve at that distance
  from the ring) and re-stretched with the rope engine. Shorter or collapsed: *unstable* (a rope
  slips off it). Back onto the ring: *stable*. A loop of the same length elsewhere: *neutral* (a
  family of equal-length translates: cylinder circles, torus meridians).
- **escape length** of a representative that is not linked (a *geometric* cage candidate), see
  below. A non-separating unlinked ring (a tunnel loop, a torus's inner equator) gets escape
  length = its length, margin 0: a flexible rope slides out of the hole.

A ring is a cage when it is topological (and not unstable), or geometric with margin >=
``cage.min_margin`` (a neutral family with margin is a sliding waist between two wider parts: a
cage, ``stable`` false). The others get ``kind = "none"`` and a ``reason``: ``unstable``,
``neutral`` (a family without margin: the rope slides off), ``no_margin``, ``duplicate_family``, or
``unclassified`` (a non-separating ring on a handled object when no linking routine is there).

Escape length (metres). A rope escaping past one side S of a separating ring must slide over S.
We follow explicit escape routes: first the routes that follow S's shape (``routes.py``: levels of
the distance from the ring and of the arc length along its skeleton, over every branch of the
field's Reeb tree, with plane sweeps from just below each tip), then plane sweeps, described here;
``escape_length`` is the smallest barrier over both kinds. A neutral family with margin keeps it
only if the escape from its two ends does (``_family_ends``). With ``cage.rope_radius`` every cage
is checked against a rope of that radius (``thickness.py``: reason ``rope_too_thick``).

Plane sweeps. A route is a unit direction d pointing into S; the
rope at level s is the boundary of the convex hull of the section of S by the plane d·x = s (a real
rope bridges concavities), closed across the cut by the ring's own crossings with that plane; the
route starts at the ring's plane and ends where the plane leaves S. Its barrier is the longest hull
perimeter along it. Routes: the ring's own normal, and tilts of ``TILTS_DEG`` from it at
``AZIMUTHS`` azimuths (a loop passes a thin flange edgewise), on both sides. ``escape_length`` =
max(length, smallest barrier over the routes). Soundness: every number computed is a lower bound of
the exact barrier of its route — hull perimeters from support values (below), sections of sides
with more than ``MAX_SIDE_EDGES`` edges from a regular subset of the edges, discrete levels — so
the estimate never exceeds the barrier of the routes tried; a route the sweep does not contain (a
non-planar loop, e.g. one that tips over a head's ears one at a time) may be shorter, and the
tilted sweeps are what keeps that gap small for flanges. Levels sit at uniform steps plus between
consecutive distinct vertex heights on the upright route (thin features are never stepped over);
a route stops as soon as its running maximum exceeds the best route so far, and a lower bound from
the part of the side near the ring rules most routes over a large side out cheaply.
"""
from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

from .linking import is_linked, ring_linking, solid_basis
from ..model.params import Params
from .rank import dense as _dense, finish_rings, hausdorff as _hausdorff, inward_normals
from ..model.results import Cage, Ring
from ..mesh.rings import Sleeve, link_loops
from .thickness import rope_fit, triangle_boxes
from . import routes
from .routes import (DIRS, PERIM_LOW, closed_pairs, cross3, crossing_pairs, geodesic_barrier,
                     hull_min_width)
from ..mesh.stretch import COLLAPSED, CONVERGED, sleeve_polyline, polyline_length, stretch_all
from ..mesh.surface import Surface
from ..model.tolerances import TOL

TILTS_DEG = (30.0, 60.0, 86.0)
AZIMUTHS = 4
MORE_TILTS_DEG = (75.0, 45.0, 15.0)  # a second grid, between the first one's azimuths
MORE_AZIMUTHS = 8
EDGE_TILTS_DEG = (0.0, 15.0, -15.0)  # from the plane of the side's two largest principal axes
EDGE_AZIMUTHS = 12
FLAT = 0.5  # a side is flat (a plate, a flange) when its smallest principal spread is below this
# fraction of the middle one: then it gets the finer plane grids whatever the first one found
FAMILY_REL_LENGTH = TOL["family_chain_rel"]
FIRST_ROUNDS = 40  # stability: rounds of the first re-stretch of every perturbed ring
MAX_SIDE_EDGES = 30000  # larger sides are swept over a regular subset of their edges


REJECTION_REASONS = ("unstable", "unverified", "neutral", "no_margin", "rope_too_thick", "duplicate_family",
                     "unclassified")
"""Why a certified ring is no cage (``Cage.reason``), in the order the stage decides."""


@dataclass
class CageStats:
    """What the stage did, for Plan.stats['cage']."""

    rings: int = 0
    topological: int = 0
    geometric: int = 0
    unstable: int = 0
    neutral: int = 0
    no_margin: int = 0
    duplicate_family: int = 0
    unclassified: int = 0
    unverified: int = 0  # waists whose perturbations gave no evidence of stability
    rope_too_thick: int = 0  # cages of a zero-thickness rope that a rope of cage.rope_radius misses
    routes: int = 0  # escape routes swept
    restretched: int = 0  # perturbed rings stretched

    def to_dict(self) -> dict[str, int]:
        return dict(self.__dict__)

    def rejections(self) -> dict[str, int]:
        return {k: getattr(self, k) for k in REJECTION_REASONS if getattr(self, k)}


# ---------------------------------------------------------------------------------------------
# sides


def side_labels(surface: Surface, sleeve: Sleeve) -> np.ndarray | None:
    """Side (0/1) of each vertex after cutting along the ring, or None when the ring does not
    separate the surface. Side 0 is what a flood from the first crossed edge's first vertex reaches
    without crossing the ring (edges crossed an odd number of times)."""
    odd = np.bincount(sleeve.edges, minlength=len(surface.edges)) % 2 == 1
    if not odd.any():
        return None
    ptr, idx, eid = surface.adjacency
    a, b = surface.edges[np.flatnonzero(odd)[0]]
    reached = _flood(ptr, idx, eid, odd, int(a))
    if reached[b]:
        return None
    return (~reached).astype(np.int8)


@njit(cache=True)
def _flood(ptr, idx, eid, blocked, start):
    nv = len(ptr) - 1
    seen = np.zeros(nv, dtype=np.bool_)
    queue = np.empty(nv, dtype=np.int64)
    seen[start] = True
    queue[0] = start
    head, tail = 0, 1
    while head < tail:
        v = queue[head]
        head += 1
        for p in range(ptr[v], ptr[v + 1]):
            if blocked[eid[p]]:
                continue
            u = idx[p]
            if not seen[u]:
                seen[u] = True
                queue[tail] = u
                tail += 1
    return seen


# ---------------------------------------------------------------------------------------------
# escape length by plane sweeps


def _frame(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centroid and principal axes (rows; the last is the ring plane's normal)."""
    c = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - c, full_matrices=False)
    return c, vt


def _directions(axis: np.ndarray, u: np.ndarray, w: np.ndarray, side_axes=None
                ) -> Iterator[tuple[float, float, np.ndarray]]:
    """(tilt [deg], azimuth [deg], unit direction) of the plane sweeps over one side, one at a
    time (a caller that stops early pays for no more): the ring's normal ``axis`` (into the
    side), tilts of ``TILTS_DEG`` at ``AZIMUTHS`` azimuths, then the finer ``MORE_TILTS_DEG`` x
    ``MORE_AZIMUTHS`` grid, then, with the side's principal axes (rows, largest spread first; or
    a function giving them, called only when these directions are reached), directions in the
    plane of its two largest axes and tilted from it by ``EDGE_TILTS_DEG`` (a thin plate at any
    angle to the neck is passed edgewise)."""
    yield 0.0, 0.0, axis
    grid = [(t, k, AZIMUTHS, 0.0) for t in sorted(TILTS_DEG, reverse=True) for k in range(AZIMUTHS)]
    grid += [(t, k, MORE_AZIMUTHS, 0.5) for t in MORE_TILTS_DEG for k in range(MORE_AZIMUTHS)]
    for tilt, k, n_az, shift in grid:  # edgewise first: it wins past flanges
        t = math.radians(tilt)
        phi = 2 * math.pi * (k + shift) / n_az
        d = math.cos(t) * axis + math.sin(t) * (math.cos(phi) * u + math.sin(phi) * w)
        yield tilt, math.degrees(phi), d / np.linalg.norm(d)
    if side_axes is not None:
        e1, e2, e3 = side_axes() if callable(side_axes) else side_axes
        for tilt in EDGE_TILTS_DEG:
            for k in range(EDGE_AZIMUTHS):
                phi = math.pi * k / EDGE_AZIMUTHS
                t = math.radians(tilt)
                d = math.cos(t) * (math.cos(phi) * e1 + math.sin(phi) * e2) + math.sin(t) * e3
                if d @ axis < 0:
                    d = -d
                if d @ axis < 1e-3:
                    continue  # parallel to the ring's plane: the ring's own sweep covers none of it
                c = float(np.clip(d @ axis, -1.0, 1.0))
                yield math.degrees(math.acos(c)), float("nan"), d


def _crossings(h: np.ndarray, levels: np.ndarray, pairs: np.ndarray, P: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """Points where the segments P[pairs[:, 0]] -> P[pairs[:, 1]] (heights h) cross the sorted
    levels, and the level index of each."""
    idx, lev, t = crossing_pairs(h, levels, pairs)
    a, b = pairs[idx, 0], pairs[idx, 1]
    return P[a] + t[:, None] * (P[b] - P[a]), lev


def _route_barrier(VS: np.ndarray, ES: np.ndarray, ring: np.ndarray, d: np.ndarray,
                   h_mean: float, stop_above: float, thin_levels: bool,
                   stop_width: float = -1.0) -> tuple[float, float]:
    """Largest hull perimeter [m] along the sweep in direction d over one side (its vertices VS
    and edges ES, local ids), or inf once it exceeds ``stop_above`` (this route cannot beat the
    best one so far). Levels are handled in chunks outward from the ring so that a route that
    loses early costs little. ``thin_levels`` adds levels between consecutive distinct vertex
    heights, so that no feature thinner than the uniform step (a flange seen edge-on by the
    upright sweep) is stepped over; tilted sweeps meet such a feature over a wide range of levels.

    Returns (largest hull perimeter, largest hull width) along the sweep, where a level's width is
    a lower bound of its hull's smallest width (``width_low``); each is inf once it exceeds its
    stop value (``stop_width`` < 0: the width is not wanted), and the sweep ends when both are."""
    want_w = stop_width >= 0.0
    if not len(VS):
        return 0.0, 0.0
    hv = VS @ d
    hr = ring @ d
    s0 = float(hr.mean())
    s1 = float(hv.max())
    if s1 <= s0:
        return 0.0, 0.0
    step = (s1 - s0) / 32.0
    levels = s0 + step * (np.arange(32) + 0.5)  # sorted and distinct: s1 > s0
    if thin_levels:
        q = 1e-3 * h_mean
        hs = np.unique(np.round(hv[hv > s0] / q)) * q
        mids = 0.5 * (hs[1:] + hs[:-1])
        if len(mids) > 64:
            mids = mids[np.linspace(0, len(mids) - 1, 64).round().astype(np.int64)]
        levels = np.unique(np.concatenate([levels, mids]))
    levels = levels[(levels > s0) & (levels < s1)]
    if not len(levels):
        return 0.0, 0.0
    u = cross3(d, (1.0, 0.0, 0.0) if abs(d[0]) < 0.9 else (0.0, 1.0, 0.0))
    u /= np.linalg.norm(u)
    w = cross3(d, u)
    ring_pairs = closed_pairs(len(ring))
    chunks = CHUNKS if routes.FAST else NO_CHUNKS
    x, y = VS @ u, VS @ w
    # the ring closes the section across the cut where a plane meets it
    rx, ry = ring @ u, ring @ w
    running, running_w, widest = _sweep_chunked(
        hv, x, y, np.ascontiguousarray(ES, dtype=np.int64), hr, rx, ry, ring_pairs, levels,
        float(stop_above), float(stop_width), want_w, DIRS[0], DIRS[1], PERIM_LOW, chunks)
    if not math.isfinite(running):
        return math.inf, math.inf
    if want_w and 0.0 < running_w <= stop_width:
        # the exact smallest width of the level whose bound is largest: still one level's true
        # width, so still at most the route's largest width, and tighter than the bound (not
        # needed once the bound is above the stop: the exact width is larger still)
        lv = levels[widest:widest + 1]
        if routes.FAST:
            pts = _level_points(hv, x, y, np.ascontiguousarray(ES, dtype=np.int64), hr, rx, ry,
                                ring_pairs, float(lv[0]))
        else:
            pts = np.vstack([_crossings(hv, lv, ES, np.column_stack([x, y]))[0],
                             _crossings(hr, lv, ring_pairs, np.column_stack([rx, ry]))[0]])
        running_w = max(running_w, hull_min_width(pts))
    return (math.inf if running > stop_above else running,
            math.inf if want_w and running_w > stop_width else running_w)


@njit(cache=True)
def _level_points(hv, x, y, ES, hr, rx, ry, ring_pairs, level):
    """The in-plane crossing points of one level on the edges, then on the ring's segments
    (``_crossings`` of both, stacked: the same points in the same order)."""
    n = 0
    for q in range(2):
        segs, h = (ES, hv) if q == 0 else (ring_pairs, hr)
        for e in range(len(segs)):
            ha, hb = h[segs[e, 0]], h[segs[e, 1]]
            if min(ha, hb) < level < max(ha, hb):
                n += 1
    out = np.empty((n, 2))
    n = 0
    for q in range(2):
        segs, h, X, Y = (ES, hv, x, y) if q == 0 else (ring_pairs, hr, rx, ry)
        for e in range(len(segs)):
            a, b = segs[e, 0], segs[e, 1]
            if min(h[a], h[b]) < level < max(h[a], h[b]):
                t = (level - h[a]) / (h[b] - h[a])
                out[n, 0] = X[a] + t * (X[b] - X[a])
                out[n, 1] = Y[a] + t * (Y[b] - Y[a])
                n += 1
    return out


@njit(cache=True)
def _level_range(levels, a, b):
    """Indices [i0, i1) of the sorted levels strictly between a and b."""
    lo, hi = min(a, b), max(a, b)
    return np.searchsorted(levels, lo, side="right"), np.searchsorted(levels, hi, side="left")


@njit(cache=True)
def _level_bounds(px, py, i0, i1, cs, sn, sup, want_w):
    """One level of a plane sweep: the sum of the support values of the points [i0, i1) in the
    directions (cs, sn) (left in ``sup``), and the lower bound of the smallest width of their
    hull (``width_low``; -1 unless ``want_w``)."""
    K = len(cs)
    sup[:] = -np.inf
    for i in range(i0, i1):
        pxi, pyi = px[i], py[i]
        for j in range(K):  # a select, not a branch: vectorised, the same values
            v = pxi * cs[j] + pyi * sn[j]
            sup[j] = v if v > sup[j] else sup[j]
    wv = -1.0
    if want_w:
        half = K // 2
        delta = np.pi / K
        wmin, wmax = np.inf, -np.inf
        for j in range(half):
            wj = sup[j] + sup[j + half]
            wmin, wmax = min(wmin, wj), max(wmax, wj)
        wv = max(wmin * np.cos(delta) - 2.0 * np.tan(delta) * wmax, 0.0)
    return sup.sum(), wv


CHUNKS = np.array([1, 4], dtype=np.int64)  # levels of _sweep_chunked's first chunks (most
# losing routes stop in them); NO_CHUNKS: every level in one pass (routes.FAST off)
NO_CHUNKS = np.zeros(0, dtype=np.int64)


@njit(cache=True)
def _sweep_chunked(hv, x, y, ES, hr, rx, ry, ring_pairs, levels, stop_above, stop_width, want_w,
                   cs, sn, perim_low, chunks):
    """The plane sweep of _route_barrier over its levels in order (outward from the ring): per
    level the support values of its crossing points (edges and the ring's own segments, in-plane
    coordinates x, y), its hull-perimeter and width bounds; stops once the running maxima exceed
    their stop values. Returns (largest perimeter or inf when stopped, largest width bound, level
    of that width). The crossing points are made chunk by chunk of levels (``chunks`` levels
    first, then the rest): a route that loses at its first levels (most of the routes tried)
    costs one cheap pass over its segments. Any chunks give the same points per level, in the
    same order, by the same arithmetic: the same results."""
    L = len(levels)
    sup = np.empty(len(cs))
    running, running_w, widest = 0.0, 0.0, -1
    n_seg = len(ES) + len(ring_pairs)
    s_i0 = np.empty(n_seg, dtype=np.int64)
    s_i1 = np.empty(n_seg, dtype=np.int64)
    k0 = 0
    c = 0
    while k0 < L:
        k1 = min(L, k0 + chunks[c]) if c < len(chunks) else L
        c += 1
        first, last = levels[k0], levels[k1 - 1]
        cnt = np.zeros(k1 - k0 + 1, dtype=np.int64)
        for q in range(2):
            segs = ES if q == 0 else ring_pairs
            h = hv if q == 0 else hr
            off = 0 if q == 0 else len(ES)
            for e in range(len(segs)):
                ha, hb = h[segs[e, 0]], h[segs[e, 1]]
                lo, hi = min(ha, hb), max(ha, hb)
                if hi <= first or lo >= last:
                    s_i0[off + e], s_i1[off + e] = k0, k0
                    continue
                i0, i1 = _level_range(levels, ha, hb)
                i0, i1 = max(i0, k0), min(i1, k1)
                s_i0[off + e], s_i1[off + e] = i0, i1
                for k in range(i0, i1):
                    cnt[k - k0 + 1] += 1
        ptr = np.cumsum(cnt)
        fill = ptr[:-1].copy()
        px = np.empty(ptr[-1])
        py = np.empty(ptr[-1])
        for q in range(2):
            segs = ES if q == 0 else ring_pairs
            h = hv if q == 0 else hr
            X = x if q == 0 else rx
            Y = y if q == 0 else ry
            off = 0 if q == 0 else len(ES)
            for e in range(len(segs)):
                a, b = segs[e, 0], segs[e, 1]
                for k in range(s_i0[off + e], s_i1[off + e]):
                    t = (levels[k] - h[a]) / (h[b] - h[a])
                    px[fill[k - k0]] = X[a] + t * (X[b] - X[a])
                    py[fill[k - k0]] = Y[a] + t * (Y[b] - Y[a])
                    fill[k - k0] += 1
        for k in range(k0, k1):
            if ptr[k - k0 + 1] == ptr[k - k0]:
                continue
            per, wv = _level_bounds(px, py, ptr[k - k0], ptr[k - k0 + 1], cs, sn, sup, want_w)
            running = max(running, perim_low * per)
            if want_w and wv > running_w:
                running_w, widest = wv, k
            if running > stop_above and (not want_w or running_w > stop_width):
                return np.inf, np.inf, widest
        k0 = k1
    return running, running_w, widest


UNSUPPORTED = "unsupported_vertices"
"""``Surface.cached`` key of a (V,) bool mask of the vertices no input data supports (set by
``pipeline.plan_mesh`` from its ``unsupported`` argument; absent on a mesh plan)."""


def unsupported_vertices(surface: Surface) -> np.ndarray | None:
    """The surface's unsupported-vertex mask (``UNSUPPORTED``), or None when it has none."""
    return surface.cached(UNSUPPORTED, lambda s: None)


def escape_length(surface: Surface, ring_points: np.ndarray, labels: np.ndarray, length: float,
                  give_up_below: float = 0.0) -> tuple[float, dict, int, float]:
    """(escape length [m], escape route, routes swept, escape width [m]) of a separating ring
    with side labels.

    The escape width is the same min over routes of the largest section along the route, with
    the section measured by (a lower bound of) its hull's smallest width instead of its
    perimeter: a rigid planar hole narrower than it cannot slide off the object along these
    routes (a closed hand is such a hole; ``grasps`` uses it beside the escape length).
    The search stops early once a route's barrier is within ``give_up_below`` of the ring's length
    (the ring cannot be a cage): the returned values are then upper bounds.

    Vertices marked unsupported (``unsupported_vertices``: a scan's reconstruction where no cloud
    point supports it, such as the bottom it closed against the table) are left out of both
    sides: every section is then a subset of the surface's, its hull no longer, so the barriers
    are lower bounds of those over the whole surface, and geometry the cloud did not see holds
    no rope."""
    V, E = surface.vertices, surface.edges
    c, axes = _frame(ring_points)
    normal, u, w = axes[2], axes[0], axes[1]
    best, route, swept = math.inf, {}, 0
    best_w = math.inf
    if routes.FAST:
        le0, le1 = labels[E[:, 0]], labels[E[:, 1]]
        cut = E[le0 != le1]
    else:
        cut = E[labels[E[:, 0]] != labels[E[:, 1]]]
    dropped = unsupported_vertices(surface)
    whole = labels  # the sides before the unsupported vertices leave them
    if dropped is not None and dropped.any():
        labels = np.where(dropped, -1, labels)  # in neither side
        if routes.FAST:
            le0, le1 = labels[E[:, 0]], labels[E[:, 1]]
    else:
        dropped = None
    h_mean = surface.mean_edge_length

    def sweep(vs, es, ring, d, stop, stop_w):  # a plane sweep started from a level
        return _route_barrier(vs, es, ring, d, h_mean, stop, False, stop_w)

    reach = float(np.linalg.norm(ring_points - c, axis=1).max())
    # the smaller side first: it is usually the way out (a cap) and is cheap to slice
    sides = []
    for side in sorted((0, 1), key=lambda k: int(np.count_nonzero(labels == k))):
        inside = labels == side
        both = (le0 == side) & (le1 == side) if routes.FAST else inside[E[:, 0]] & inside[E[:, 1]]
        local = np.cumsum(inside) - 1
        ES = routes.local_edges(E, both, local) if routes.FAST else local[E[both]]
        if not len(ES):
            if dropped is not None and np.any(whole == side):
                # a side with nothing the input supports holds nothing: the rope slides over it
                if length < best:
                    best, route = length, {"how": "unsupported_side",
                                           "side_vertices": int(np.count_nonzero(whole == side))}
                best_w = 0.0
            continue
        VS = V[inside]
        sides.append((VS, ES))
        if best <= length + give_up_below:
            continue
        # routes that follow the side's shape: the Reeb branches of the distance from the ring
        ends = np.where(inside[cut[:, 0]], cut[:, 0], cut[:, 1])
        boundary = local[np.unique(ends[inside[ends]])]  # (all of them without unsupported ones)
        graph = None
        if routes.FAST:  # the side's graph cut from the surface's: no sort per side
            lengths = surface.cached("cage_edge_norms", lambda s: routes.edge_norms(s.vertices, s.edges))
            graph = routes.side_graph(surface.adjacency, inside, lengths, both)
        gb, gw, groute = geodesic_barrier(VS, ES, ring_points, boundary, sweep, best, best_w,
                                          length + give_up_below, graph)
        swept += 1
        best_w = min(best_w, gw)
        if gb < best:
            best, route = gb, groute
    for VS, ES in sides:  # then the plane sweeps
        if best <= length + give_up_below:
            break
        if len(ES) > MAX_SIDE_EDGES:
            # a regular subset of the edges: every section keeps points about stride edges apart;
            # hulls of subsets are shorter, so this only ever lowers the estimate
            ES = ES[::int(math.ceil(len(ES) / MAX_SIDE_EDGES))]
        ax = normal if (VS.mean(axis=0) - c) @ normal >= 0 else -normal
        near = None
        if math.isfinite(best):
            # the sections of the side's part near the ring are subsets of the full sections, so
            # their hulls give a lower bound on a route's barrier that already rules most routes
            # out, at the cost of the near part only
            dv = np.linalg.norm(VS - c, axis=1)
            vnear = dv <= reach + 0.5 * best
            en = ES[vnear[ES[:, 0]] & vnear[ES[:, 1]]]
            if 0 < len(en) < 0.7 * len(ES):
                near = (VS[vnear], (np.cumsum(vnear) - 1)[en])
        done = False
        first = len(TILTS_DEG) * AZIMUTHS
        spread = np.linalg.svd(VS - VS.mean(axis=0), full_matrices=False, compute_uv=False)
        flat = spread[2] < FLAT * spread[1]
        for i, (tilt, az, d) in enumerate(_directions(ax, u, w, lambda: _frame(VS)[1])):
            if i > first and not flat and route.get("how") != "plane_sweep":
                break  # the finer grids only past plates or where plane sweeps are the way off
            swept += 1
            # widths from the first grid only: the others are there for lengths past plates
            sw = best_w if i <= first else -1.0
            if near is not None and not any(map(math.isfinite, _route_barrier(
                    near[0], near[1], ring_points, d, h_mean, best, tilt == 0.0, sw))):
                continue  # lower bounds above the best route's: this one cannot win
            b, bw = _route_barrier(VS, ES, ring_points, d, h_mean, best, tilt == 0.0, sw)
            best_w = min(best_w, bw)
            if b < best:
                best = b
                route = {"how": "plane_sweep", "side_vertices": int(len(VS)),
                         "direction": [float(x) for x in d], "tilt_deg": tilt,
                         "azimuth_deg": None if math.isnan(az) else az}
            if best <= length + give_up_below:
                done = True
                break
        if done:
            break
    if not math.isfinite(best):
        best = length
    if not math.isfinite(best_w):
        best_w = 0.0
    esc = max(length, best)
    if route:
        route["barrier"] = float(best)
    return esc, route, swept, float(best_w)


# ---------------------------------------------------------------------------------------------
# stability


def offset_sleeves(surface: Surface, ring: Ring, delta: float) -> list[Sleeve | None]:
    """The ring pushed by ``delta`` [m] along the surface to each side (two sleeves; None where no
    closed offset loop was found): loops of the isocurve at distance ``delta`` from the ring, told
    apart by the side of the ring's binormal (inward normal x tangent) they lie on.

    With routes.FAST the k-d tree's pick among a dense point's near-tied ring points (which
    normal its binormal takes) is asked of the tree only where it could change a loop's side:
    where the binormals from both tied points give some loop point sides of different signs."""
    P = ring.points
    D = _dense(P, delta / 4)
    normals = np.ascontiguousarray(ring.normals, dtype=np.float64)
    alt = None
    if routes.FAST:
        P = np.ascontiguousarray(P, dtype=np.float64)
        nn, rows, other = routes.nearest_tie_pairs(P, D)
        if len(rows):
            if other is not None:  # two tied points each: either may be the tree's
                alt = nn.copy()
                alt[rows] = other
            else:
                nn[rows] = cKDTree(P).query(D[rows])[1]
        B = _binormals(D, normals, nn)
    else:
        nn = cKDTree(P).query(D)[1]
        T = np.roll(D, -1, axis=0) - np.roll(D, 1, axis=0)
        T /= np.maximum(np.linalg.norm(T, axis=1, keepdims=True), 1e-300)
        B = np.cross(ring.normals[nn], T)
        B /= np.maximum(np.linalg.norm(B, axis=1, keepdims=True), 1e-300)
    V = surface.vertices
    rho = 2.0 * delta
    near = _in_box(surface, D.min(axis=0) - rho, D.max(axis=0) + rho)
    tree = None if routes.FAST else cKDTree(D)
    dist = _within(D, V[near], rho) if routes.FAST else None
    if dist is None:
        tree = tree or cKDTree(D)
        dist, _ = tree.query(V[near], distance_upper_bound=rho)
    loops = _local_isocurve(surface, near, np.where(np.isfinite(dist), dist, 1e3 * rho), delta)
    qs = [s.points(surface) for s in loops]
    found = []
    if tree is None and qs:
        # the tree's index on ties (it picks the side), the same distances: every loop's points
        # in one scan (each point's answer is its own), so at most one tree for the ties
        jj, dd = routes.nearest_and_distance_as_tree(D, np.vstack(qs))
        a = 0
        for q in qs:
            found.append((jj[a:a + len(q)], dd[a:a + len(q)]))
            a += len(q)
    else:
        found = [tree.query(q)[::-1] for q in qs]
    if alt is not None and _tie_matters(qs, found, D, B, _binormals(D, normals, alt), delta):
        nn[rows] = cKDTree(P).query(D[rows])[1]  # the pick matters: the tree's
        B = _binormals(D, normals, nn)
    best: list[Sleeve | None] = [None, None]
    best_n = [0, 0]
    for s, q, (j, d) in zip(loops, qs, found):
        if d.max() > 2.0 * delta:
            continue
        side = np.einsum("ij,ij->i", q - D[j], B[j])
        k = 0 if np.all(side > 0) else 1 if np.all(side < 0) else -1
        if k >= 0 and len(s.edges) > best_n[k]:  # the longest loop wholly on one side
            best[k], best_n[k] = s, len(s.edges)
    return best


def _tie_matters(qs: list[np.ndarray], found: list, D: np.ndarray, B: np.ndarray,
                 B_alt: np.ndarray, delta: float) -> bool:
    """Whether a point of a loop that offset_sleeves judges (its farthest point within
    2 ``delta`` of the dense points D) lies on different sides by the binormals B and B_alt:
    ``found`` holds each loop's nearest dense points and distances. Where no point does, every
    mix of the two binormals per dense point judges every loop alike."""
    for q, (j, d) in zip(qs, found):
        if d.max() > 2.0 * delta:
            continue
        x = np.einsum("ij,ij->i", q - D[j], B[j])
        y = np.einsum("ij,ij->i", q - D[j], B_alt[j])
        if np.any((x > 0) != (y > 0)) or np.any((x < 0) != (y < 0)):
            return True
    return False


@njit(cache=True)
def _binormals(D, normals, nn):
    """offset_sleeves' unit binormals normals[nn] x tangent at the dense points D (the tangent
    from the two neighbours), with its numpy arithmetic (np.cross's products, row norms adding
    the squares in order)."""
    n = len(D)
    B = np.empty((n, 3))
    for i in range(n):
        p, q = i - 1 if i > 0 else n - 1, i + 1 if i + 1 < n else 0
        t0, t1, t2 = D[q, 0] - D[p, 0], D[q, 1] - D[p, 1], D[q, 2] - D[p, 2]
        ln = max(np.sqrt(t0 * t0 + t1 * t1 + t2 * t2), 1e-300)
        t0, t1, t2 = t0 / ln, t1 / ln, t2 / ln
        a0, a1, a2 = normals[nn[i], 0], normals[nn[i], 1], normals[nn[i], 2]
        b0, b1, b2 = a1 * t2 - a2 * t1, a2 * t0 - a0 * t2, a0 * t1 - a1 * t0
        ln = max(np.sqrt(b0 * b0 + b1 * b1 + b2 * b2), 1e-300)
        B[i, 0], B[i, 1], B[i, 2] = b0 / ln, b1 / ln, b2 / ln
    return B


WITHIN_CELLS = 1 << 20  # _within's grid: at most this many cells (else the k-d tree's query)


def _within(D: np.ndarray, X: np.ndarray, rho: float) -> np.ndarray | None:
    """Distance [m] from each row of X to the nearest point of D where it is below rho, inf
    elsewhere: ``cKDTree(D).query(X, distance_upper_bound=rho)[0]`` (the same squared distances,
    added in the same order, the same strict bound), by a grid of cells a little wider than rho
    over D. None where that grid would have more than WITHIN_CELLS cells."""
    if not len(D):
        return None
    cell = 1.001 * rho
    lo = D.min(axis=0)
    dims = np.floor((D.max(axis=0) - lo) / cell).astype(np.int64) + 1
    if not rho > 0.0 or float(np.prod(dims.astype(float))) > WITHIN_CELLS:
        return None
    return _within_kernel(np.ascontiguousarray(D), np.ascontiguousarray(X), lo, cell, dims, rho * rho)


@njit(cache=True)
def _within_kernel(D, X, lo, cell, dims, bound):
    n0, n1, n2 = dims[0], dims[1], dims[2]
    key = np.empty(len(D), dtype=np.int64)
    head = np.zeros(n0 * n1 * n2 + 1, dtype=np.int64)
    for i in range(len(D)):
        c0 = min(int((D[i, 0] - lo[0]) / cell), n0 - 1)
        c1 = min(int((D[i, 1] - lo[1]) / cell), n1 - 1)
        c2 = min(int((D[i, 2] - lo[2]) / cell), n2 - 1)
        key[i] = (c0 * n1 + c1) * n2 + c2
        head[key[i] + 1] += 1
    for c in range(len(head) - 1):
        head[c + 1] += head[c]
    fill = head[:-1].copy()
    ids = np.empty(len(D), dtype=np.int64)
    for i in range(len(D)):
        ids[fill[key[i]]] = i
        fill[key[i]] += 1
    out = np.full(len(X), np.inf)
    for q in range(len(X)):
        x0, x1, x2 = X[q, 0], X[q, 1], X[q, 2]
        f0, f1, f2 = (x0 - lo[0]) / cell, (x1 - lo[1]) / cell, (x2 - lo[2]) / cell
        if f0 < -1.0 or f1 < -1.0 or f2 < -1.0 or f0 >= n0 + 1.0 or f1 >= n1 + 1.0 or f2 >= n2 + 1.0:
            continue  # farther than a cell from every point of D
        c0, c1, c2 = int(np.floor(f0)), int(np.floor(f1)), int(np.floor(f2))
        best = np.inf
        for a in range(max(c0 - 1, 0), min(c0 + 2, n0)):
            for b in range(max(c1 - 1, 0), min(c1 + 2, n1)):
                for c in range(max(c2 - 1, 0), min(c2 + 2, n2)):
                    k = (a * n1 + b) * n2 + c
                    for p in range(head[k], head[k + 1]):
                        i = ids[p]
                        d0, d1, d2 = x0 - D[i, 0], x1 - D[i, 1], x2 - D[i, 2]
                        sq = d0 * d0 + d1 * d1 + d2 * d2
                        if sq < best:
                            best = sq
        if best < bound:
            out[q] = np.sqrt(best)
    return out


def _in_box(surface: Surface, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Indices of the vertices inside the box [lo, hi] (vertices sorted by x once per surface)."""
    order, xs = surface.x_order
    cand = order[np.searchsorted(xs, lo[0], side="left"):np.searchsorted(xs, hi[0], side="right")]
    if routes.FAST:  # the same test without the temporaries
        return _box_filter(cand, surface.vertices, float(lo[1]), float(lo[2]), float(hi[1]),
                           float(hi[2]))
    P = surface.vertices[cand]
    return cand[np.all((P[:, 1:] >= lo[1:]) & (P[:, 1:] <= hi[1:]), axis=1)]


@njit(cache=True)
def _box_filter(cand, V, lo1, lo2, hi1, hi2):
    """The candidates whose y and z lie in [lo, hi], in their order."""
    out = np.empty(len(cand), dtype=np.int64)
    n = 0
    for c in cand:
        y, z = V[c, 1], V[c, 2]
        if y >= lo1 and z >= lo2 and y <= hi1 and z <= hi2:
            out[n] = c
            n += 1
    return out[:n]


def _local_isocurve(surface: Surface, near: np.ndarray, values: np.ndarray, c: float
                    ) -> list[Sleeve]:
    """Loops of the isocurve ``value == c`` of a function given on the ``near`` vertices only and
    larger than c everywhere else (so only edges at near vertices can cross it); the same loops
    as rings.isocurve_sleeves on the whole function, at the cost of the near part."""
    if not len(near):
        return []
    f = np.full(surface.n_vertices, max(1e3 * abs(c), float(values.max())))
    f[near] = values
    span = float(values.max() - values.min()) or 1.0
    eps = 1e-9 * span  # keep c off vertex values: every crossing strictly inside its edge
    for _ in range(8):
        if not np.any(np.abs(values - c) < eps):
            break
        c += 3.1 * eps
    ptr, _, eid = surface.adjacency
    E = surface.edges
    if routes.FAST:
        crossed = _crossed_at(ptr, eid, E, near, f, c)
    else:
        k = ptr[near + 1] - ptr[near]
        idx = np.repeat(ptr[near], k) + (np.arange(int(k.sum())) - np.repeat(np.cumsum(k) - k, k))
        cand = eid[idx]
        ea, eb = f[E[cand, 0]], f[E[cand, 1]]
        crossed = np.zeros(len(E), dtype=np.bool_)
        crossed[cand[(ea < c) != (eb < c)]] = True
    if not crossed.any():
        return []
    out_e, out_f, lp = link_loops(crossed, surface.edge_faces, surface.face_edges)
    fa, fb = f[E[out_e, 0]], f[E[out_e, 1]]
    t = (c - fa) / (fb - fa)
    return [Sleeve(out_e[lp[i]:lp[i + 1]].copy(), t[lp[i]:lp[i + 1]].copy(),
                   out_f[lp[i]:lp[i + 1]].copy(), float(c)) for i in range(len(lp) - 1)]


@njit(cache=True)
def _crossed_at(ptr, eid, E, near, f, c):
    """The edges at the ``near`` vertices whose ends lie on either side of c (a mask)."""
    crossed = np.zeros(len(E), dtype=np.bool_)
    for v in near:
        for p in range(ptr[v], ptr[v + 1]):
            e = eid[p]
            if (f[E[e, 0]] < c) != (f[E[e, 1]] < c):
                crossed[e] = True
    return crossed


def stability(surface: Surface, rings: list[Ring], params: Params, stats: CageStats,
              links: list | None = None, shorter: dict | None = None, scale: float = 1.0
              ) -> list[tuple[str, list[str]]]:
    """Per ring: ("stable" | "neutral" | "unstable" | "unknown", what each side did).

    ``links``: per ring its linking numbers with the solid basis (None: unlinked). A perturbation
    of a linked ring is a homotopy on the surface: it keeps the linking class and cannot
    collapse. A perturbed loop that collapses or stretches into another class crossed a feature
    narrower than the perturbation (a thin handle beside large triangles, whose mean edge length
    sets the distance): ``jumped``, no evidence either way. ``shorter`` (filled when given): ring
    index -> the converged sleeve of the shortest loop of the ring's class its perturbations
    reached, for a linked ring that is unstable. ``scale``: of the perturbation distance."""
    links = links if links is not None else [None] * len(rings)
    linked = [lk is not None and is_linked(np.asarray(lk)) for lk in links]
    basis = solid_basis(surface) if any(linked) else None
    h = surface.mean_edge_length
    delta = scale * params["cage.perturbation"] * h
    jobs, owner = [], []
    for i, r in enumerate(rings):
        for s in offset_sleeves(surface, r, delta):
            if s is not None:
                jobs.append(s)
                owner.append(i)
    # two stages: a few rounds first, which already settle the rings that roll off (the rope never
    # gets longer, so once it is shorter than the ring the verdict is in), then the rest in full
    results = list(stretch_all(surface, jobs, FIRST_ROUNDS)[0]) if jobs else []
    again = []
    for k, ((status, out), i) in enumerate(zip(results, owner)):
        # a linked ring's shorter loop is stretched in full too: it is where the rope goes
        if status not in (CONVERGED, COLLAPSED) and (linked[i] or
                polyline_length(sleeve_polyline(surface, out)[0]) >=
                rings[i].length * (1 - TOL["family_length_rel"])):
            again.append(k)
    if again:
        more, _ = stretch_all(surface, [results[k][1] for k in again], params["max_stretch_rounds"])
        for k, res in zip(again, more):
            results[k] = res
    stats.restretched += len(jobs)
    sides: list[list[str]] = [[] for _ in rings]
    spacing = h / 4
    for i, (status, out) in zip(owner, results):
        r = rings[i]
        tol_len = TOL["family_length_rel"] * r.length
        if status == COLLAPSED:
            sides[i].append("jumped" if linked[i] else "collapse")
            continue
        pts, a, b, t = sleeve_polyline(surface, out)
        if linked[i] and _linking_class(ring_linking(surface, pts, inward_normals(surface, a, b, t),
                                                     basis)) != _linking_class(links[i]):
            sides[i].append("jumped")
            continue
        L = polyline_length(pts)
        if L < r.length - tol_len:
            sides[i].append("shorter")
            if shorter is not None and linked[i] and status == CONVERGED and \
                    L < min(polyline_length(sleeve_polyline(surface, shorter[i])[0])
                            if i in shorter else np.inf, r.length):
                shorter[i] = out
            continue
        if status != CONVERGED:
            sides[i].append("unconverged")
            continue
        d = _hausdorff(_dense(r.points, spacing), _dense(pts, spacing))
        if d <= max(params["merge_tolerance"] * h, 0.5 * delta):
            sides[i].append("returns")
        elif L <= r.length + tol_len:
            sides[i].append("translate")
        else:
            sides[i].append("longer_elsewhere")
    out: list[tuple[str, list[str]]] = []
    for s in sides:
        if any(x in ("collapse", "shorter") for x in s):
            out.append(("unstable", s))
        elif "translate" in s:
            out.append(("neutral", s))
        elif any(x in ("returns", "longer_elsewhere") for x in s):
            out.append(("stable", s))
        else:
            out.append(("unknown", s))
    return out


# ---------------------------------------------------------------------------------------------
# linking


def _linking(surface: Surface, rings: list[Ring], need: list[bool]) -> list[list[int] | None]:
    """Linking numbers with the solid's H1 basis for the rings that need them (None: unknown)."""
    out: list[list[int] | None] = [None] * len(rings)
    if surface.genus == 0:
        return [[] for _ in rings]
    basis = solid_basis(surface)
    if not basis.verified:  # no proof that the loops span H1 of the solid: linking unknown
        return out
    for i, r in enumerate(rings):
        if need[i]:
            out[i] = [int(x) for x in np.asarray(ring_linking(surface, r.points, r.normals, basis))]
    return out


# ---------------------------------------------------------------------------------------------
# the stage


def _linking_class(lk: list[int] | None) -> tuple[int, ...] | None:
    """Linking vector up to the ring's direction (first non-zero entry positive)."""
    if lk is None:
        return None
    v = [int(x) for x in lk]
    first = next((x for x in v if x), 0)
    return tuple(-x for x in v) if first < 0 else tuple(v)


def _families(rings: list[Ring], kinds: list[str], links: list, reach: float) -> list[int]:
    """Family id per ring: same kind and linking class, lengths within FAMILY_REL_LENGTH, and
    chained by neighbours closer than ``reach`` [m] (symmetric Hausdorff distance). Linked rings
    of one class and length are one family wherever they lie: they go around the same handle
    (a torus's meridians), so one of them is enough."""
    n = len(rings)
    parent = list(range(n))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    lo = [r.points.min(axis=0) for r in rings]
    hi = [r.points.max(axis=0) for r in rings]
    trees: dict[int, cKDTree] = {}

    def within(i: int, j: int) -> bool:
        for x, y in ((i, j), (j, i)):
            t = trees.get(y) or trees.setdefault(y, cKDTree(rings[y].points))
            d, _ = t.query(rings[x].points, distance_upper_bound=reach)
            if not np.all(np.isfinite(d)):
                return False
        return True

    for i in range(n):
        for j in range(i + 1, n):
            if kinds[i] != kinds[j] or links[i] != links[j] or rings[i].separating != rings[j].separating:
                continue
            li, lj = rings[i].length, rings[j].length
            if abs(li - lj) > FAMILY_REL_LENGTH * max(li, lj):
                continue
            if find(i) == find(j):
                continue
            if kinds[i] == "topological" and links[i] is not None and any(links[i]):
                parent[find(i)] = find(j)
                continue
            if np.any(lo[i] - hi[j] > reach) or np.any(lo[j] - hi[i] > reach):
                continue
            if within(i, j):
                parent[find(i)] = find(j)
    return [find(i) for i in range(n)]


def _family_ends(surface: Surface, rings: list[Ring], sleeves: list[Sleeve], ms: list[int],
                 rep: int, cage: Cage, min_margin: float, stats: CageStats) -> None:
    """A neutral family slides along the surface at no cost: its cage holds only if the escape
    from where the sliding ends keeps the margin too. The escape from the family's two ends (the
    members whose centres are farthest apart) replaces the representative's where it is
    smaller (the ring's own length kept: the family's members are of one length)."""
    cs = np.array([rings[k].points.mean(axis=0) for k in ms])
    a = int(np.argmax(np.linalg.norm(cs - cs[ms.index(rep)], axis=1)))
    b = int(np.argmax(np.linalg.norm(cs - cs[a], axis=1)))
    for k in {ms[a], ms[b]} - {rep}:
        labels = side_labels(surface, sleeves[k]) if rings[k].separating else None
        if labels is None:
            continue
        esc, route, n, width = escape_length(surface, rings[k].points, labels, rings[k].length,
                                             give_up_below=min_margin)
        stats.routes += n
        margin = float(esc - rings[k].length)
        if margin < cage.margin:
            cage.escape_length, cage.margin = float(cage.length + margin), margin
            cage.escape_route.update(route, family_end=int(rings[k].id))
        if width < (cage.escape_width if cage.escape_width is not None else math.inf):
            cage.escape_width = width


def _thick_rope(surface: Surface, ring: Ring, cage: Cage, rho: float, min_margin: float,
                boxes: dict) -> str | None:
    """"rope_too_thick" when a rope of radius rho [m] does not fit along the ring, or (a waist)
    loses its margin by not reaching the ring's bottom (cage.thickness); None when it still cages.
    The rope's figures go into the escape route."""
    if "boxes" not in boxes:  # the triangles' bounding boxes, once per stage
        boxes["boxes"] = triangle_boxes(surface.vertices, surface.faces)
    fits, centre, push = rope_fit(surface.vertices, surface.faces, ring.points, ring.normals, rho,
                                  boxes["boxes"])
    blocked = int(np.count_nonzero(push < 0))
    info = {"radius": rho, "fits": fits, "blocked_points": blocked}
    reason = None
    if not fits:
        reason = "rope_too_thick"
    elif cage.kind == "geometric" and cage.margin is not None:
        excess = max(0.0, polyline_length(centre) - ring.length - 2.0 * math.pi * rho)
        info.update(excess=excess, margin=cage.margin - excess)
        if cage.margin - excess < min_margin:
            reason = "rope_too_thick"
    cage.escape_route["rope"] = info
    return reason


# family members whose stability is tested (the shortest ones): enough to find one a rope rests on
TESTED_PER_FAMILY = 3
SLIDES = 8  # an unstable linked ring follows its shorter perturbations at most this often


def _closer(surface: Surface, ring: Ring, link: list[int], params: Params, stats: CageStats
            ) -> tuple[tuple[str, list[str]], Sleeve | None]:
    """Stability of a linked ring by perturbations a quarter and a sixteenth as far, for one
    whose perturbations all jumped to another class (a handle thinner than the distance).
    Returns (verdict, the shorter loop of its class reached or None)."""
    verdict: tuple[str, list[str]] = ("unknown", ["jumped"])
    for scale in (0.25, 0.0625):
        found: dict[int, Sleeve] = {}
        v = stability(surface, [ring], params, stats, [link], found, scale)[0]
        if any(x != "jumped" for x in v[1]):
            return v, found.get(0)
    return verdict, None


def _slide(surface: Surface, ring: Ring, sleeve: Sleeve, out: Sleeve, params: Params,
           stats: CageStats) -> tuple[Ring, Sleeve, list[int], tuple[str, list[str]], int]:
    """A rope on an unstable linked ring slides to the shorter loop of its class that a
    perturbation reached (``out``, converged) and stays linked: the handle's cage is there, not
    lost. Follow the slides (each shortens the ring) while the new ring, certified like every
    ring, is unstable too. Returns (ring, sleeve, linking, stability, slides made)."""
    basis = solid_basis(surface)
    lk = [int(x) for x in ring_linking(surface, ring.points, ring.normals, basis)]
    verdict = ("unstable", ["shorter"])
    slides = 0
    while slides < SLIDES:
        new, _, new_sleeves = finish_rings(surface, [(sleeve, out)], params)
        if not new:  # the shorter loop fails the geodesic certificate: keep the verdict
            break
        r, slides = new[0], slides + 1
        r.id, r.support, r.source, r.isovalue = ring.id, ring.support, ring.source, ring.isovalue
        r.initial_points, r.initial_length = ring.initial_points, ring.initial_length
        if ring.initial_points is not None:
            h2 = 0.5 * surface.mean_edge_length
            r.moved = _hausdorff(_dense(ring.initial_points, h2), _dense(r.points, h2))
        ring, sleeve = r, new_sleeves[0]
        lk = [int(x) for x in ring_linking(surface, ring.points, ring.normals, basis)]
        found: dict[int, Sleeve] = {}
        verdict = stability(surface, [ring], params, stats, [lk], found)[0]
        if verdict[0] != "unstable" or 0 not in found:
            break
        out = found[0]
    return ring, sleeve, lk, verdict, slides


def classify(surface: Surface, rings: list[Ring], sleeves: list[Sleeve], params: Params,
             isovalue_step: float) -> tuple[list[Ring], CageStats]:
    """Fill ``ring.cage`` for every ring; return the rings that cage (all with ``cage.keep_all``,
    the others with kind "none") and the stage's counts.

    Order of work (cheap first): linking of non-separating rings, families, stability of a few
    members per family, escape length of each family's representative only."""
    stats = CageStats(rings=len(rings))
    if not rings:
        return [], stats
    min_margin = params["cage.min_margin"]
    links = _linking(surface, rings, [not r.separating for r in rings])
    linked: list[bool | None] = []
    for r, lk in zip(rings, links):
        linked.append(False if r.separating else (None if lk is None else is_linked(np.asarray(lk))))
    kinds = ["topological" if lk else "geometric" for lk in linked]
    reach = 3.0 * isovalue_step + 4.0 * params["cage.perturbation"] * surface.mean_edge_length
    fam = _families(rings, kinds, [_linking_class(x) for x in links], reach)
    members: dict[int, list[int]] = {}
    for i, f in enumerate(fam):
        members.setdefault(f, []).append(i)
    tested = []
    for f, ms in members.items():
        ms.sort(key=lambda i: (rings[i].length, -rings[i].support))
        tested.extend(ms[:TESTED_PER_FAMILY])
    topo_links = [links[i] if kinds[i] == "topological" else None for i in tested]
    shorter: dict[int, Sleeve] = {}
    stab: dict[int, tuple[str, list[str]]] = dict(zip(tested, stability(
        surface, [rings[i] for i in tested], params, stats, topo_links, shorter)))
    for k, i in enumerate(tested):
        if stab[i][1] and all(x == "jumped" for x in stab[i][1]):
            # a linked ring's perturbations all crossed the handle: closer ones tell
            stab[i], more = _closer(surface, rings[i], links[i], params, stats)
            if more is not None:
                shorter[k] = more
    slid: dict[int, int] = {}
    for k, out in shorter.items():
        i = tested[k]
        if stab[i][0] == "unstable":
            rings[i], sleeves[i], links[i], stab[i], slid[i] = _slide(
                surface, rings[i], sleeves[i], out, params, stats)
    if slid:  # slid rings may have met others of their class: families again
        fam = _families(rings, kinds, [_linking_class(x) for x in links], reach)
        members = {}
        for i, f in enumerate(fam):
            members.setdefault(f, []).append(i)
        for f, ms in members.items():
            ms.sort(key=lambda i: (rings[i].length, -rings[i].support))
            if not any(i in stab for i in ms):
                stab.update(zip(ms[:TESTED_PER_FAMILY], stability(
                    surface, [rings[i] for i in ms[:TESTED_PER_FAMILY]], params, stats,
                    [links[i] for i in ms[:TESTED_PER_FAMILY]])))
    # representative of each family: where a rope rests (stable, else neutral), then the shortest,
    # then the best supported
    pref = {"stable": 0, "neutral": 1, "unknown": 2, "unstable": 3}
    rep: dict[int, int] = {}
    for f, ms in members.items():
        rep[f] = min((i for i in ms if i in stab),
                     key=lambda i: (pref[stab[i][0]], rings[i].length, -rings[i].support))
        if kinds[rep[f]] == "topological" and len(ms) > 2:
            # every member cages (linked, whatever its length): report the middle of the family
            # (a handle's meridian half-way along it, not one at its foot by the table) - the
            # member nearest the members' mean centre among those within 2 % of the shortest
            cs = np.array([rings[i].points.mean(axis=0) for i in ms])
            short = min(rings[i].length for i in ms)
            near = [k for k, i in enumerate(ms) if rings[i].length <= (1.0 + FAMILY_REL_LENGTH) * short]
            mid = ms[min(near, key=lambda k: float(np.linalg.norm(cs[k] - cs.mean(axis=0))))]
            if mid not in stab:
                stab[mid] = stability(surface, [rings[mid]], params, stats, [links[mid]])[0]
            if stab[mid][0] != "unstable":
                rep[f] = mid
    extent: dict[int, float] = {}
    for f, ms in members.items():
        cs = np.array([rings[i].points.mean(axis=0) for i in ms])
        extent[f] = float(np.max(np.linalg.norm(cs[:, None] - cs[None], axis=2))) if len(cs) > 1 else 0.0
    keep: list[Ring] = []
    boxes: dict = {}
    for i, r in enumerate(rings):
        st, what = stab.get(i, ("untested", []))
        f = fam[i]
        cage = Cage(kind=kinds[i], length=float(r.length), stable=(st == "stable"),
                    linking=list(links[i] or []), family_extent=extent[f], family=int(f))
        cage.escape_route = {"candidate": kinds[i] if linked[i] is not None else "unknown",
                             "stability": st, "perturbed": what, "family_size": len(members[f])}
        if slid.get(i):
            cage.escape_route["slid"] = slid[i]
        reason = None
        if rep[f] != i:
            reason = "duplicate_family"
        elif linked[i] is None:
            reason = "unclassified"
        elif st == "unstable":
            reason = "unstable"
        elif kinds[i] == "geometric" and st not in ("stable", "neutral"):
            # a waist is a cage only where a rope rests: no perturbation came back with evidence
            # (no offset loop on either side, or none converged), so nothing shows that it does
            reason = "unverified"
        elif kinds[i] == "geometric":
            labels = side_labels(surface, sleeves[i]) if r.separating else None
            if labels is None:  # a tunnel loop: the rope slides out of the hole
                cage.escape_length, cage.margin = float(r.length), 0.0
                cage.escape_route.update(how="tunnel", note="non-separating and not linked")
            else:
                esc, route, n, width = escape_length(surface, r.points, labels, r.length,
                                                     give_up_below=min_margin)
                stats.routes += n
                cage.escape_length, cage.margin = float(esc), float(esc - r.length)
                cage.escape_width = width
                cage.escape_route.update(route)
                if st == "neutral" and cage.margin >= min_margin and len(members[f]) > 1:
                    _family_ends(surface, rings, sleeves, members[f], i, cage, min_margin, stats)
            if cage.margin < min_margin:
                # a sliding family without margin is reported as neutral: the rope slides off
                reason = "neutral" if st == "neutral" else "no_margin"
        if reason is None and params["cage.rope_radius"] > 0.0:
            reason = _thick_rope(surface, r, cage, params["cage.rope_radius"], min_margin, boxes)
        if reason is not None:
            setattr(stats, reason, getattr(stats, reason) + 1)
            cage.reason = reason
            cage.kind = "none"
        else:
            setattr(stats, cage.kind, getattr(stats, cage.kind) + 1)
        r.cage = cage
        if reason is None or params["cage.keep_all"]:
            keep.append(r)
    return keep, stats
