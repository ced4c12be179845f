"""Headless pictures of a plan: the mesh shaded by the field, critical points, rings and grasps.

The surface goes through a small numpy z-buffer rasterizer (matplotlib's painter's algorithm
mis-orders faces and is slow at 100k faces); the overlays are drawn with matplotlib (Agg) on top,
depth-tested against that z-buffer: the parts hidden behind the object are drawn faint.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..model.results import Plan

RING_COLOR = "#ffd000"  # exact core colour of ring strokes (tests look for it): geometric cages
RING_COLORS = {"geometric": RING_COLOR, "topological": "#00c853", "none": "#9e9e9e"}
RING_LEGEND = (("topological", "topological cage"), ("geometric", "geometric cage (label: margin)"),
               ("none", "no cage (cage.keep_all)"))


def ring_color(ring) -> str:
    """Stroke colour of a ring by its cage kind."""
    cage = getattr(ring, "cage", None)
    return RING_COLORS.get(cage.kind, RING_COLOR) if cage is not None else RING_COLOR


def ring_tag(rank: int, ring) -> str:
    """Label next to a ring: its rank, and the margin of a geometric cage in cm."""
    cage = getattr(ring, "cage", None)
    if cage is not None and cage.kind == "geometric" and cage.margin is not None:
        return f"{rank} +{100 * cage.margin:.1f}cm"
    if cage is not None and cage.kind == "topological":
        return f"{rank} T"
    return str(rank)
AXIS_COLORS = ("#e41a1c", "#1a9e1a", "#1f5fd6")  # hand frame x, y, z
TIP_COLOR = "#ff7f00"
KIND_STYLE = {  # critical point kind -> (marker, colour, label)
    "split": ("^", "#00e5ff", "split"),
    "merge": ("v", "#ff00ff", "merge"),
    "tail": ("*", "#ffffff", "tail (T-critical)"),
}
FIELD_CMAP = "coolwarm"  # blue (ground) -> red (far)
TOP_RINGS = 5  # drawn bold
LABELLED_RINGS = 12  # rank printed next to the ring
MAX_GRASPS_DRAWN = 40  # the best ones; the title says how many there are

# view directions (azimuth, elevation) in degrees about the up axis; azimuth 0 looks along +y
VIEWS = [("front", 0.0, 10.0), ("side", 90.0, 10.0), ("top", 35.0, 55.0), ("back", 180.0, 10.0),
         ("below", 215.0, -40.0), ("side 2", 270.0, 10.0)]


# ---------------------------------------------------------------------------------------------
# camera and rasterizer


def view_basis(up: np.ndarray, azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """Rows (right, screen-up, towards the viewer) of a camera looking at the object.

    ``up`` is the object's up direction; azimuth turns about it, elevation tilts towards it."""
    u = np.asarray(up, dtype=np.float64)
    u = u / np.linalg.norm(u)
    # a horizontal reference: the world axis least aligned with up
    ref = np.eye(3)[int(np.argmin(np.abs(u)))] if abs(u[1]) > 0.9 else np.array([0.0, 1.0, 0.0])
    fwd0 = ref - u * (ref @ u)
    fwd0 /= np.linalg.norm(fwd0)
    side0 = np.cross(fwd0, u)
    a, e = math.radians(azimuth_deg), math.radians(elevation_deg)
    horiz = math.cos(a) * fwd0 + math.sin(a) * side0  # viewing direction, horizontal part
    view = math.cos(e) * horiz - math.sin(e) * u  # from camera into the scene
    back = -view
    right = np.cross(view, u)
    if np.linalg.norm(right) < 1e-9:  # looking straight along up
        right = side0
    right /= np.linalg.norm(right)
    screen_up = np.cross(right, view)
    return np.vstack([right, screen_up, back])


def rasterize(tri_xy: np.ndarray, tri_depth: np.ndarray, width: int, height: int,
              max_batch: int = 2_000_000) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Z-buffer triangles given in pixel coordinates (x right, y down; pixel centres at +0.5).

    ``tri_xy`` (F, 3, 2), ``tri_depth`` (F, 3), smaller depth = nearer. Returns per pixel
    (height, width): the nearest face index (-1 = background), its barycentric weights
    (height, width, 3) and depth (inf = background)."""
    n_pix = width * height
    zbuf = np.full(n_pix, np.inf)
    fbuf = np.full(n_pix, -1, dtype=np.int64)
    bbuf = np.zeros((n_pix, 3))
    x0 = np.clip(np.floor(tri_xy[:, :, 0].min(axis=1) - 0.5), 0, width - 1).astype(np.int64)
    x1 = np.clip(np.ceil(tri_xy[:, :, 0].max(axis=1) - 0.5), 0, width - 1).astype(np.int64)
    y0 = np.clip(np.floor(tri_xy[:, :, 1].min(axis=1) - 0.5), 0, height - 1).astype(np.int64)
    y1 = np.clip(np.ceil(tri_xy[:, :, 1].max(axis=1) - 0.5), 0, height - 1).astype(np.int64)
    bw, bh = x1 - x0 + 1, y1 - y0 + 1
    on_screen = (tri_xy[:, :, 0].max(axis=1) >= 0) & (tri_xy[:, :, 0].min(axis=1) <= width) & (
        tri_xy[:, :, 1].max(axis=1) >= 0) & (tri_xy[:, :, 1].min(axis=1) <= height)
    count = np.where(on_screen, bw * bh, 0)
    # batches of faces whose bounding boxes hold at most max_batch candidate pixels together
    csum = np.cumsum(count)
    starts = [0]
    while starts[-1] < len(count):
        base = csum[starts[-1] - 1] if starts[-1] > 0 else 0
        stop = int(np.searchsorted(csum, base + max_batch, side="right"))
        starts.append(max(stop, starts[-1] + 1))
    for lo, hi in zip(starts[:-1], starts[1:]):
        faces = np.arange(lo, hi)[count[lo:hi] > 0]
        if len(faces) == 0:
            continue
        reps = count[faces]
        f = np.repeat(faces, reps)
        k = np.arange(len(f)) - np.repeat(np.cumsum(reps) - reps, reps)
        px = x0[f] + k % bw[f]
        py = y0[f] + k // bw[f]
        cx, cy = px + 0.5, py + 0.5
        a, b, c = tri_xy[f, 0], tri_xy[f, 1], tri_xy[f, 2]
        # barycentric weights from signed areas; either winding is accepted
        area = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
        ok = np.abs(area) > 1e-12
        inv = np.where(ok, 1.0 / np.where(ok, area, 1.0), 0.0)
        w0 = ((b[:, 0] - cx) * (c[:, 1] - cy) - (b[:, 1] - cy) * (c[:, 0] - cx)) * inv
        w1 = ((c[:, 0] - cx) * (a[:, 1] - cy) - (c[:, 1] - cy) * (a[:, 0] - cx)) * inv
        w2 = 1.0 - w0 - w1
        eps = -1e-7
        inside = ok & (w0 >= eps) & (w1 >= eps) & (w2 >= eps)
        f, w0, w1, w2 = f[inside], w0[inside], w1[inside], w2[inside]
        pix = (py * width + px)[inside]
        d = w0 * tri_depth[f, 0] + w1 * tri_depth[f, 1] + w2 * tri_depth[f, 2]
        # z-test: the buffer keeps the minimum depth; candidates equal to it win
        np.minimum.at(zbuf, pix, d)
        win = d == zbuf[pix]
        fbuf[pix[win]] = f[win]
        bbuf[pix[win]] = np.column_stack([w0[win], w1[win], w2[win]])
    return (fbuf.reshape(height, width), bbuf.reshape(height, width, 3),
            zbuf.reshape(height, width))


def vertex_normals(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit face normals and area-weighted unit vertex normals."""
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    vn = np.zeros_like(v)
    for i in range(3):
        np.add.at(vn, f[:, i], fn)
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-300)
    vn /= np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)
    return fn, vn


@dataclass
class Camera:
    """Orthographic camera: ``basis`` rows (right, up, back), ``center`` [m], ``scale`` [px/m]."""

    basis: np.ndarray
    center: np.ndarray
    scale: float
    width: int
    height: int

    def project(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (n, 2) (x right, y down) and depth (n,) [m], nearer = smaller."""
        c = (np.asarray(p, dtype=np.float64).reshape(-1, 3) - self.center) @ self.basis.T
        xy = np.column_stack([0.5 * self.width + self.scale * c[:, 0],
                              0.5 * self.height - self.scale * c[:, 1]])
        return xy, -c[:, 2]


@dataclass
class View:
    """One rendered panel: the shaded image and the buffers the overlays are tested against."""

    camera: Camera
    rgb: np.ndarray  # (h, w, 3) float in [0, 1]
    depth: np.ndarray  # (h, w)
    name: str


def shade_view(vertices: np.ndarray, faces: np.ndarray, values: np.ndarray | None,
               camera: Camera, name: str = "", isolines: int = 16) -> View:
    """Render the mesh: colour from the per-vertex ``values`` (blue -> red), Lambert lighting,
    thin isolines of the values and a dark silhouette; white background."""
    from matplotlib import colormaps

    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    fn, vn = vertex_normals(v, f)
    xy, depth = camera.project(v)
    fcam = fn @ camera.basis.T
    # the mesh is closed: faces turned away from the camera are hidden by others (cull them)
    front = fcam[:, 2] > -1e-9
    idx = np.flatnonzero(front)
    fid, bary, zbuf = rasterize(xy[f[idx]], depth[f[idx]], camera.width, camera.height)
    hit = fid >= 0
    face = idx[fid[hit]]
    w = bary[hit]
    tri = f[face]
    n = np.einsum("pk,pkj->pj", w, vn[tri])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    # across creases (boxes, booleans) the averaged normal is wrong: use the face's own
    crease = np.einsum("ij,ij->i", n, fn[face]) < math.cos(math.radians(35))
    n[crease] = fn[face[crease]]
    n = n @ camera.basis.T
    light = np.array([-0.35, 0.55, 0.76])
    light /= np.linalg.norm(light)
    lambert = 0.38 + 0.62 * np.clip(n @ light, 0.0, 1.0)

    rgb = np.ones((camera.height, camera.width, 3))
    if values is not None and len(values) == len(v):
        val = np.einsum("pk,pk->p", w, np.asarray(values, dtype=np.float64)[tri])
        lo, hi = float(np.min(values)), float(np.max(values))
        t = (val - lo) / (hi - lo) if hi > lo else np.zeros_like(val)
        base = colormaps[FIELD_CMAP](np.clip(t, 0.0, 1.0))[:, :3]
    else:
        t = None
        base = np.tile([0.75, 0.75, 0.78], (len(face), 1))
    rgb[hit] = base * lambert[:, None]

    if t is not None and isolines > 0:
        band = np.full((camera.height, camera.width), -1, dtype=np.int64)
        band[hit] = np.floor(t * (isolines + 1) - 1e-9).astype(np.int64)
        edge = np.zeros_like(hit)
        edge[:, 1:] |= (band[:, 1:] != band[:, :-1]) & hit[:, 1:] & hit[:, :-1]
        edge[1:, :] |= (band[1:, :] != band[:-1, :]) & hit[1:, :] & hit[:-1, :]
        rgb[edge] *= 0.72
    # silhouette: object pixels next to background
    sil = np.zeros_like(hit)
    sil[:, 1:] |= hit[:, 1:] != hit[:, :-1]
    sil[1:, :] |= hit[1:, :] != hit[:-1, :]
    rgb[sil & hit] *= 0.35
    return View(camera, rgb, zbuf, name)


def visible(view: View, points: np.ndarray, bias: float) -> np.ndarray:
    """Whether each point [m] is in front of the shaded surface (within ``bias`` [m]).

    Lenient at silhouettes: hidden only if the surface at all 3x3 neighbouring pixels is nearer."""
    xy, d = view.camera.project(points)
    h, w = view.depth.shape
    px = np.floor(xy[:, 0]).astype(np.int64)
    py = np.floor(xy[:, 1]).astype(np.int64)
    far = np.full(len(d), -np.inf)
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            qx, qy = px + dx, py + dy
            inside = (qx >= 0) & (qx < w) & (qy >= 0) & (qy < h)
            z = np.full(len(d), np.inf)
            z[inside] = view.depth[qy[inside], qx[inside]]
            far = np.maximum(far, z)
    return d <= far + bias


# ---------------------------------------------------------------------------------------------
# the picture


def _subdivide(poly: np.ndarray, closed: bool, step: float) -> np.ndarray:
    """Points along a polyline [m] at most ``step`` apart (closed: back to the first point)."""
    p = np.vstack([poly, poly[:1]]) if closed else poly
    out = [p[:1]]
    for a, b in zip(p[:-1], p[1:]):
        n = max(int(math.ceil(np.linalg.norm(b - a) / step)), 1)
        t = np.linspace(0.0, 1.0, n + 1)[1:, None]
        out.append(a + t * (b - a))
    return np.vstack(out)


def _draw_polylines(ax, view: View, polys: list[np.ndarray], bias: float, color: str, lw: float,
                    outline: bool = True, zorder: float = 3.0) -> None:
    """Draw 3-D polylines (already subdivided) as two collections: the visible segments solid
    (with a dark outline), the segments hidden behind the surface faint."""
    from matplotlib import patheffects
    from matplotlib.collections import LineCollection

    polys = [p for p in polys if len(p) >= 2]
    if not polys:
        return
    pts = np.vstack(polys)
    # segment k joins points k and k+1 unless k is the last point of a polyline
    ends = np.cumsum([len(p) for p in polys]) - 1
    starts = np.setdiff1d(np.arange(len(pts) - 1), ends)
    vis = visible(view, pts, bias)
    xy, _ = view.camera.project(pts)
    seg = np.stack([xy[starts], xy[starts + 1]], axis=1)
    seg_vis = vis[starts] & vis[starts + 1]
    ax.add_collection(LineCollection(seg[~seg_vis], colors=color, linewidths=0.6 * lw, alpha=0.3,
                                     zorder=zorder - 1, capstyle="round"))
    shown = LineCollection(seg[seg_vis], colors=color, linewidths=lw, zorder=zorder,
                           capstyle="round", joinstyle="round")
    if outline:
        shown.set_path_effects([patheffects.Stroke(linewidth=lw + 2.0, foreground="black"),
                                patheffects.Normal()])
    ax.add_collection(shown)


def _draw_points(ax, view: View, pts: np.ndarray, bias: float, **style) -> None:
    """Scatter 3-D points, those hidden behind the surface faint."""
    if len(pts) == 0:
        return
    vis = visible(view, pts, bias)
    xy, _ = view.camera.project(pts)
    for show, alpha in ((vis, 1.0), (~vis, 0.25)):
        if show.any():
            ax.scatter(xy[show, 0], xy[show, 1], alpha=alpha, **style)


def scene_points(plan: Plan) -> np.ndarray:
    """(n, 3) every point a view must frame: the object's vertices, hands and fingertips [m]."""
    pts = [np.asarray(plan.vertices, dtype=np.float64)]
    for g in plan.grasps:
        pts.append(np.vstack([g.position, g.fingertips]))
    return np.vstack(pts)


def plan_title(plan: Plan) -> str:
    """One line naming the object and counting its critical points, rings and grasps."""
    c = plan.critical_counts()
    name = plan.input.get("name") or plan.input.get("path") or "object"
    ground = ""
    shown = f", best {MAX_GRASPS_DRAWN} drawn" if len(plan.grasps) > MAX_GRASPS_DRAWN else ""
    if plan.field is not None:
        fld = plan.field
        ground = f", ground: {fld.ground_regions} patch(es), \u03c7 {fld.ground_euler}"
    return (f"{Path(str(name)).name}: {len(plan.vertices)} vertices, {len(plan.faces)} faces, "
            f"genus {plan.mesh.genus}{ground} | critical: {c['split']} split, {c['merge']} merge, "
            f"{c['tail']} tail | rings: {len(plan.rings)} (from {plan.initial_rings} initial) | "
            f"grasps: {len(plan.grasps)}{shown} ({plan.rejected_grasps} rejected)")


def render_png(plan: Plan, path: str | Path, views: int = 3, size: tuple[int, int] = (1600, 600)
               ) -> None:
    """Write a PNG of ``size`` (width, height) pixels with ``views`` panels side by side (front,
    side, top, ...): the object shaded by the field, critical points, rings and grasps."""
    # no pyplot: no global backend state, safe off the main thread and without a display
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    views = int(min(max(views, 1), len(VIEWS)))
    width, height = int(size[0]), int(size[1])
    top_px, bottom_px, bar_px = 34, 40, 90
    panel_w = (width - bar_px) // views
    panel_h = height - top_px - bottom_px
    v = np.asarray(plan.vertices, dtype=np.float64)
    f = np.asarray(plan.faces, dtype=np.int64)
    scene = scene_points(plan)
    lo, hi = scene.min(axis=0), scene.max(axis=0)
    center = 0.5 * (lo + hi)
    radius = max(float(np.linalg.norm(scene - center, axis=1).max()), 1e-9)
    scale = 0.47 * min(panel_w, panel_h) / radius
    diag = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0))) if len(v) else 1.0
    bias = 0.02 * diag
    up = np.asarray(plan.up, dtype=np.float64) if plan.up is not None else np.array([0, 0, 1.0])
    values = plan.field.values if plan.field is not None else None

    fig = Figure(figsize=(width / 100.0, height / 100.0), dpi=100)
    FigureCanvasAgg(fig)
    fig.patch.set_facecolor("white")
    fig.text(0.5, 1.0 - 0.5 * top_px / height, plan_title(plan), ha="center", va="center", fontsize=10)
    for i in range(views):
        name, az, el = VIEWS[i]
        cam = Camera(view_basis(up, az, el), center, scale, panel_w, panel_h)
        view = shade_view(v, f, values, cam, name)
        ax = fig.add_axes([i * panel_w / width, bottom_px / height, panel_w / width,
                           panel_h / height])
        ax.imshow(view.rgb, extent=(0, panel_w, panel_h, 0), interpolation="nearest")
        ax.set_xlim(0, panel_w)
        ax.set_ylim(panel_h, 0)
        ax.set_axis_off()
        ax.text(6, 14, name, fontsize=9, color="0.25")
        _draw_overlays(ax, view, plan, bias, diag)

    # colour bar of the field [m]
    if values is not None and len(values):
        cax = fig.add_axes([(width - bar_px + 8) / width, (bottom_px + 0.15 * panel_h) / height,
                            12 / width, 0.7 * panel_h / height])
        sm = ScalarMappable(cmap=FIELD_CMAP,
                            norm=Normalize(float(np.min(values)), float(np.max(values))))
        cb = fig.colorbar(sm, cax=cax)
        cb.ax.tick_params(labelsize=7)
        cb.set_label("AGD [m]", fontsize=8)
    kinds = {getattr(r.cage, "kind", "geometric") for r in plan.rings}
    handles = [Line2D([], [], color=RING_COLORS[k], lw=3, label=label, path_effects=[])
               for k, label in RING_LEGEND if k in kinds] or [
                   Line2D([], [], color=RING_COLOR, lw=3, label="stretched ring", path_effects=[])]
    handles += [
               Line2D([], [], color=AXIS_COLORS[0], lw=2, label="hand x (approach)"),
               Line2D([], [], color=AXIS_COLORS[1], lw=2, label="hand y"),
               Line2D([], [], color=AXIS_COLORS[2], lw=2, label="hand z"),
               Line2D([], [], color="0.2", marker="o", ls="", markerfacecolor=TIP_COLOR,
                      label="finger tips")]
    for kind, (marker, color, label) in KIND_STYLE.items():
        handles.append(Line2D([], [], marker=marker, ls="", color=color, markeredgecolor="black",
                              markersize=9, label=label))
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8, frameon=False,
               bbox_to_anchor=(0.5, 0.0))
    fig.savefig(str(path), dpi=100, facecolor="white")


def _draw_overlays(ax, view: View, plan: Plan, bias: float, diag: float) -> None:
    """Rings, grasps and critical points of one panel."""
    step = 2.0 / view.camera.scale  # about two pixels
    lift = 0.004 * diag  # rings sit this far outside the surface
    bold: dict[str, list[np.ndarray]] = {}
    thin: dict[str, list[np.ndarray]] = {}
    for rank, ring in enumerate(plan.rings):
        pts = np.asarray(ring.points, dtype=np.float64)
        if len(pts) < 2:
            continue
        nrm = np.asarray(ring.normals, dtype=np.float64)
        if nrm.shape == pts.shape:
            pts = pts - lift * nrm  # normals point inwards
        # rings come ranked: the top ones drawn boldest, labels only for the first few
        color = ring_color(ring)
        (bold if rank < TOP_RINGS else thin).setdefault(color, []).append(_subdivide(pts, True, step))
        if rank < LABELLED_RINGS:
            vis = visible(view, pts, bias)
            if vis.any():
                xy, d = view.camera.project(pts)
                j = int(np.flatnonzero(vis)[np.argmin(d[vis])])
                ax.text(xy[j, 0] + 5, xy[j, 1] - 5, ring_tag(rank, ring), fontsize=7, color="black",
                        zorder=6, bbox=dict(boxstyle="round,pad=0.1", fc=color, ec="none", alpha=0.8))
    for color, polys in thin.items():
        _draw_polylines(ax, view, polys, bias, color, 1.6, zorder=3.5)
    for color, polys in bold.items():
        _draw_polylines(ax, view, polys, bias, color, 3.0, zorder=4)

    grasps = plan.grasps[:MAX_GRASPS_DRAWN]
    if grasps:
        axis_len = 0.07 * diag
        hands = np.array([np.asarray(g.position, dtype=np.float64) for g in grasps])
        rots = np.array([np.asarray(g.rotation, dtype=np.float64) for g in grasps])
        tips = [np.asarray(g.fingertips, dtype=np.float64).reshape(-1, 3) for g in grasps]
        fingers = [_subdivide(np.vstack([p, t]), False, step)
                   for p, ts in zip(hands, tips) for t in ts]
        _draw_polylines(ax, view, fingers, bias, "0.35", 0.9, outline=False, zorder=3.8)
        for k in range(3):
            axes = [_subdivide(np.vstack([p, p + axis_len * r[:, k]]), False, step)
                    for p, r in zip(hands, rots)]
            _draw_polylines(ax, view, axes, bias, AXIS_COLORS[k], 1.8, outline=False, zorder=5)
        _draw_points(ax, view, hands, bias, s=10, c="black", zorder=6)
        _draw_points(ax, view, np.vstack(tips), bias, s=22, c=TIP_COLOR, edgecolors="black",
                     linewidths=0.6, zorder=6)

    if plan.critical_points:
        v = np.asarray(plan.vertices, dtype=np.float64)
        for kind, (marker, color, _label) in KIND_STYLE.items():
            ids = [c.vertex for c in plan.critical_points if c.kind == kind]
            if not ids:
                continue
            _draw_points(ax, view, v[np.asarray(ids, dtype=np.int64)], bias, marker=marker, s=70,
                         c=color, edgecolors="black", linewidths=0.8, zorder=7)
