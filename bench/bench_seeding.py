"""What seeding fewer rings could save, and what it would lose: `python bench/bench_seeding.py
[MESH ...]` (default: the generated 5k bottle, mug and genus-2 solid and the real models of
../shared/meshes that issue 18 times).

Per mesh: prepare, field, topology and the isocurve rings of the plan (no homology seeds), each
stretched alone (``stretch.stretch_sleeve``: its status and rounds), and the converged ones
merged into loops as ``rank.finish_rings`` merges them (same tolerance; the first ring to reach
a loop is its representative). Prints:

- ``rounds``: all rounds; ``on found``: the rounds of rings whose loop an earlier ring had
  reached (what any skip of duplicates could save at most, if it knew the outcome in advance);
- for genus-0 surfaces, the nesting skip of issue 18's first lever ("seed fewer isovalues
  where the Reeb graph says one ring per arc suffices"): the isocurves are disjoint circles on
  a sphere, so they are the edges of a tree whose nodes are the regions between them; a ring
  with members of one loop on both of its sides is *sandwiched*, and in the smooth theory
  (curve-shortening flow keeps disjoint curves disjoint) it would reach that loop too, so it
  need not be stretched. ``sandwiched``: such rings and their rounds; ``elsewhere``: those
  of them that in fact reach another loop or collapse; ``lost``: loops that no unsandwiched
  ring reaches (the skip would not return them).

The regions are the connected pieces of the faces' level bands (each face split by the levels
it spans, pieces joined across the edges whose value range holds their band), so thin bands
without a vertex inside still connect. Times are this run's; the figures are counts."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components

# this checkout's package, not whichever one is installed (an editable install of another tree)
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rope_caging.benchmark import SHARED, initial_sleeves  # noqa: E402
from rope_caging.cage.rank import dense, hausdorff  # noqa: E402
from rope_caging.mesh import stretch  # noqa: E402
from rope_caging.mesh.prepare import load_mesh  # noqa: E402
from rope_caging.mesh.rings import Sleeve  # noqa: E402
from rope_caging.objects import shapes  # noqa: E402

REAL = ("armadillo.obj", "horse.ply", "feline.off", "venus-original.off")


def stretched_loops(surface, sleeves, params) -> tuple[list[str], np.ndarray]:
    """Per ring: its loop's label (``L<k>``, k in order of first arrival), ``collapsed`` or
    ``unconverged``; and its rounds."""
    args = stretch._numba_surface_args(surface)
    gtol = stretch.TOL["newton_gradient"] * surface.mean_edge_length
    h = surface.mean_edge_length
    tol = params["merge_tolerance"] * h
    reps: list[tuple[float, np.ndarray]] = []
    labels, rounds = [], []
    for s in sleeves:
        st, se, t, sf, r, _, _ = stretch.stretch_sleeve(
            *args, s.edges.astype(np.int64), s.t.astype(np.float64), s.faces.astype(np.int64),
            int(params["max_stretch_rounds"]), gtol, stretch.FAST)
        rounds.append(r)
        if st != stretch.CONVERGED:
            labels.append("collapsed" if st == stretch.COLLAPSED else "unconverged")
            continue
        pts = stretch.sleeve_polyline(surface, Sleeve(se, t, sf, s.isovalue))[0]
        length, d = stretch.polyline_length(pts), dense(pts, h / 4)
        for k, (l2, d2) in enumerate(reps):
            if abs(l2 - length) <= 0.01 * length + 2 * tol and hausdorff(d2, d) <= tol:
                labels.append(f"L{k}")
                break
        else:
            reps.append((length, d))
            labels.append(f"L{len(reps) - 1}")
    return labels, np.asarray(rounds, dtype=np.int64)


def curve_tree(surface, values: np.ndarray, sleeves) -> tuple[np.ndarray, np.ndarray, int]:
    """The isocurves as tree edges: per ring (lower region, upper region), and the number of
    regions. Regions: connected (face, band) pieces, band = the number of ring levels below."""
    F, E, EF = surface.faces, surface.edges, surface.edge_faces
    levels = np.unique([s.isovalue for s in sleeves])
    band = np.searchsorted(levels, values, side="right")
    b0, b1 = band[F].min(axis=1), band[F].max(axis=1)
    off = np.concatenate([[0], np.cumsum(b1 - b0 + 1)])
    inner = np.flatnonzero((EF[:, 0] >= 0) & (EF[:, 1] >= 0))
    e0 = np.minimum(band[E[inner, 0]], band[E[inner, 1]])
    e1 = np.maximum(band[E[inner, 0]], band[E[inner, 1]])
    rep = e1 - e0 + 1
    edge = np.repeat(inner, rep)
    k = np.repeat(e0, rep) + np.arange(rep.sum()) - np.repeat(np.cumsum(rep) - rep, rep)
    fa, fb = EF[edge, 0], EF[edge, 1]
    n = int(off[-1])
    A = coo_matrix((np.ones(len(edge)), (off[fa] + k - b0[fa], off[fb] + k - b0[fb])),
                   shape=(n, n))
    count, region = connected_components(A, directed=False)
    ends = np.empty((len(sleeves), 2), dtype=np.int64)
    for i, s in enumerate(sleeves):
        j = int(np.searchsorted(levels, s.isovalue, side="right"))  # between bands j-1 and j
        f = int(s.faces[0])
        ends[i] = region[off[f] + j - 1 - b0[f]], region[off[f] + j - b0[f]]
    return ends, np.asarray([s.isovalue for s in sleeves]), count


def nesting_skip(ends: np.ndarray, levels: np.ndarray, count: int, labels: list[str]
                 ) -> list[str | None] | None:
    """Per ring: the loop that sandwiches it (members of that loop on both of its sides; the
    first such loop found), or None; None for the whole where the curves do not form one tree
    (not a genus-0 surface). Rings between the same two regions (a band with no vertex
    between them) are ordered by level."""
    pairs = sorted({tuple(sorted(e)) for e in ends.tolist() if e[0] != e[1]})
    if len(pairs) != count - 1 or any(e[0] == e[1] for e in ends.tolist()):
        return None
    T = coo_matrix((np.ones(len(pairs)), tuple(np.array(pairs).T)), shape=(count, count))
    if connected_components(T, directed=False)[0] != 1:
        return None
    order, parent = breadth_first_order(T, 0, directed=False)
    size = np.ones(count, dtype=np.int64)  # subtree sizes, bottom-up
    for v in order[::-1]:
        if parent[v] >= 0:
            size[parent[v]] += size[v]
    start = np.zeros(count, dtype=np.int64)  # preorder numbers: a subtree is an interval
    fill = {}
    for v in order[1:]:
        p = parent[v]
        start[v] = fill.get(p, start[p] + 1)
        fill[p] = start[v] + size[v]

    def below_child(x: int, child: int) -> bool:
        return bool(start[child] <= start[x] < start[child] + size[child])

    members: dict[str, list[int]] = {}
    for j, x in enumerate(labels):
        if x.startswith("L"):
            members.setdefault(x, []).append(j)
    out: list[str | None] = [None] * len(labels)
    for i, (lo, hi) in enumerate(ends.tolist()):
        child = hi if parent[hi] == lo else lo  # the ring's edge cuts off the child's subtree
        for lab, js in members.items():
            sides = set()
            for j in js:
                if j == i:
                    continue
                if sorted(ends[j].tolist()) == sorted((lo, hi)):  # parallel: by level
                    sides.add(below_child(lo if levels[j] < levels[i] else hi, child))
                else:
                    sides.add(below_child(int(ends[j, 0]), child))
                if len(sides) == 2:
                    break
            if len(sides) == 2:
                out[i] = lab
                break
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("meshes", nargs="*")
    a = ap.parse_args(argv)
    todo: list[tuple[str, tuple[np.ndarray, np.ndarray]]] = []
    if a.meshes:
        todo = [(Path(m).name, load_mesh(m)) for m in a.meshes]
    else:
        for name in ("bottle", "mug", "genus2"):
            m = shapes.SHAPES[name](faces_hint=5000)
            todo.append((f"{name}-5000", (m.vertices, m.faces)))
        todo += [(m, load_mesh(str(SHARED / m))) for m in REAL if (SHARED / m).exists()]
    print("isocurve rings stretched one by one; rounds are stretch rounds")
    print(f"{'mesh':22s} {'genus':>5s} {'rings':>5s} {'loops':>5s} {'rounds':>7s} {'on found':>9s}"
          f" {'sandwiched':>16s} {'elsewhere':>9s} {'lost':>9s}")
    for name, (V, F) in todo:
        params, surface, field, sleeves = initial_sleeves(V, F)
        labels, rounds = stretched_loops(surface, sleeves, params)
        loops = sorted({x for x in labels if x.startswith("L")})
        seen: set[str] = set()
        on_found = 0
        for x, r in zip(labels, rounds):
            if x in seen:
                on_found += int(r)
            seen.add(x)
        row = (f"{name:22s} {surface.genus:5d} {len(sleeves):5d} {len(loops):5d} "
               f"{int(rounds.sum()):7d} {on_found:9d}")
        skip = nesting_skip(*curve_tree(surface, field.values, sleeves), labels) \
            if surface.genus == 0 else None
        if skip is None:
            print(row + f" {'(not a tree)':>16s}", flush=True)
            continue
        sandwiched = np.array([x is not None for x in skip])
        elsewhere = sum(1 for x, lab in zip(skip, labels) if x is not None and x != lab)
        lost = [x for x in loops if not any(lab == x and by is None
                                             for lab, by in zip(labels, skip))]
        print(row + f" {int(sandwiched.sum()):5d} ({int(rounds[sandwiched].sum()):7d} r)"
              f" {elsewhere:9d} {len(lost):4d} of {len(loops):d}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
