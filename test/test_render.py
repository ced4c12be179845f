"""Pictures of a plan: PNG size and content, the rasterizer's z-buffer, the HTML viewer."""
from __future__ import annotations

import json
import re
import shutil
import subprocess

import numpy as np
import pytest
from matplotlib import image as mpimg

from rope_caging.objects import shapes
from rope_caging.views.html import write_html
from rope_caging.views.render import RING_COLOR, Camera, rasterize, render_png, shade_view, view_basis, \
    visible
from rope_caging.model.results import CriticalPoint, Field, Grasp, MeshInfo, Plan, Ring


def _ring_circle(center: np.ndarray, radius: float, n: int = 48) -> Ring:
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    radial = np.column_stack([np.cos(a), np.sin(a), np.zeros(n)])
    zeros = np.zeros(n, dtype=int)
    length = 2 * np.pi * radius
    return Ring(id=0, points=center + radius * radial, normals=-radial, edge_a=zeros,
                edge_b=zeros - 1, edge_t=np.zeros(n), length=length, initial_length=1.2 * length,
                separating=True)


def _grasps(ring: Ring, k: int = 3, stand_off: float = 0.03, depth: float = 0.008) -> list[Grasp]:
    out = []
    n = len(ring.points)
    for i in range(0, n, n // k):
        p, x = ring.points[i], ring.normals[i]
        t = ring.points[(i + 1) % n] - ring.points[i - 1]
        y = t - x * (t @ x)
        y /= np.linalg.norm(y)
        w = (ring.points - p) @ y
        tips = np.vstack([p + depth * x + (w.max() - 0.003) * y, p + depth * x + (w.min() + 0.003) * y])
        out.append(Grasp(ring_id=ring.id, score=1.0, position=p - stand_off * x,
                         rotation=np.column_stack([x, y, np.cross(x, y)]),
                         orientation=np.array([0.0, 0.0, 0.0, 1.0]), fingertips=tips, sample=p,
                         width=float(w.max() - w.min())))
    return out


def _plan(mesh, rings: list[Ring], grasps: list[Grasp]) -> Plan:
    v = np.asarray(mesh.vertices)
    values = v[:, 2].copy()  # height stands in for the geodesic field here
    field = Field(values=values, sources=np.flatnonzero(values == 0), ground_regions=1,
                  ground_euler=1, order=np.argsort(values, kind="stable"))
    info = MeshInfo(vertices=len(v), faces=len(mesh.faces), components=1, genus=0,
                    watertight=True, bbox_diagonal=float(mesh.scale))
    crit = [CriticalPoint(vertex=int(np.argmax(values)), value=float(values.max()), kind="tail")]
    return Plan(mesh=info, up=np.array([0.0, 0.0, 1.0]), params={}, field=field,
                critical_points=crit, initial_rings=50, rings=rings, timing_s={}, vertices=v,
                faces=np.asarray(mesh.faces), grasps=grasps, input={"name": "bottle"})


@pytest.fixture(scope="module")
def bottle_plan() -> Plan:
    m = shapes.bottle(faces_hint=3000)
    ring = _ring_circle(np.array([0.0, 0.0, m.metadata["neck_z"]]), m.metadata["neck_radius"])
    return _plan(m, [ring], _grasps(ring))


def _count_color(png: np.ndarray, hex_color: str, tol: float = 2.5 / 255) -> int:
    rgb = np.array([int(hex_color[i:i + 2], 16) / 255 for i in (1, 3, 5)])
    return int(np.sum(np.all(np.abs(png[:, :, :3] - rgb) <= tol, axis=2)))


def test_png_has_size_and_ring_pixels(bottle_plan, tmp_path):
    out = tmp_path / "plan.png"
    render_png(bottle_plan, out, views=3, size=(1200, 500))
    png = mpimg.imread(out)
    assert png.shape[:2] == (500, 1200)
    with_ring = _count_color(png, RING_COLOR)
    # without the rings (the legend swatch stays) the ring colour all but disappears
    bare = Plan(**{**bottle_plan.__dict__, "rings": []})
    render_png(bare, tmp_path / "bare.png", views=3, size=(1200, 500))
    without = _count_color(mpimg.imread(tmp_path / "bare.png"), RING_COLOR)
    assert with_ring > without + 150


@pytest.mark.parametrize("views,size", [(1, (400, 300)), (4, (1600, 600))])
def test_png_views_and_size(bottle_plan, tmp_path, views, size):
    out = tmp_path / "v.png"
    render_png(bottle_plan, out, views=views, size=size)
    assert mpimg.imread(out).shape[:2] == (size[1], size[0])


def test_png_without_field_rings_or_grasps(tmp_path):
    m = shapes.sphere(faces_hint=1280)
    plan = _plan(m, [], [])
    plan.field = None
    render_png(plan, tmp_path / "s.png", views=2, size=(600, 300))
    assert mpimg.imread(tmp_path / "s.png").shape[:2] == (300, 600)


def test_rasterizer_nearest_triangle_wins_in_any_order():
    rng = np.random.default_rng(3)
    tri = np.array([[[2.0, 2.0], [30.0, 4.0], [10.0, 28.0]]])
    tris = np.concatenate([tri, tri + rng.uniform(-1, 1, (1, 3, 2))])
    depth = np.array([[5.0, 5.0, 5.0], [1.0, 1.2, 0.8]])
    for order in ([0, 1], [1, 0]):
        fid, bary, z = rasterize(tris[order], depth[order], 32, 32)
        near = order.index(1)
        both = fid >= 0
        assert both.sum() > 200
        # wherever the near triangle covers the pixel it is the one kept
        assert np.all(z[fid == near] < 2.0)
        assert np.allclose(bary[both].sum(axis=1), 1.0)
        assert np.all(bary[both] >= -1e-6)


def test_rasterizer_covers_a_square_without_gaps_or_batches_mattering():
    sq = np.array([[4.0, 4.0], [20.0, 4.0], [20.0, 20.0], [4.0, 20.0]])
    tris = np.array([sq[[0, 1, 2]], sq[[0, 2, 3]]])
    depth = np.zeros((2, 3))
    fid, _, _ = rasterize(tris, depth, 24, 24)
    assert np.sum(fid >= 0) == 16 * 16  # pixel centres 4.5 .. 19.5: exactly 16 x 16
    fid2, _, _ = rasterize(tris, depth, 24, 24, max_batch=10)
    assert np.array_equal(fid >= 0, fid2 >= 0)


def test_shaded_sphere_covers_its_disc_and_depth_tests_points():
    m = shapes.sphere(radius=1.0, faces_hint=5120)
    center = m.bounds.mean(axis=0)
    cam = Camera(view_basis(np.array([0, 0, 1.0]), 30.0, 20.0), center, 40.0, 100, 100)
    view = shade_view(m.vertices, m.faces, m.vertices[:, 2], cam)
    covered = np.isfinite(view.depth).sum()
    assert covered == pytest.approx(np.pi * 40.0 ** 2, rel=0.03)
    toward = cam.basis[2]  # unit vector towards the viewer
    pts = np.array([center + 1.1 * toward, center - 1.1 * toward, center + 3.0 * cam.basis[0]])
    assert visible(view, pts, bias=0.02).tolist() == [True, False, True]


@pytest.mark.parametrize("up", [[0, 0, 1], [0, 1, 0], [1, 0, 0], [0.3, -0.2, 0.9]])
@pytest.mark.parametrize("az,el", [(0, 0), (90, 10), (35, 55), (200, -40)])
def test_view_basis_is_a_right_handed_frame_keeping_up_up(up, az, el):
    b = view_basis(np.array(up, dtype=float), az, el)
    assert np.allclose(b @ b.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(b) == pytest.approx(1.0)
    u = np.array(up, dtype=float) / np.linalg.norm(up)
    assert b[0] @ u == pytest.approx(0.0, abs=1e-12)  # horizon stays level
    assert b[1] @ u == pytest.approx(np.cos(np.radians(el)), abs=1e-9)
    assert b[2] @ u == pytest.approx(np.sin(np.radians(el)), abs=1e-9)


def test_html_is_self_contained_and_embeds_counts(bottle_plan, tmp_path):
    out = tmp_path / "plan.html"
    write_html(bottle_plan, out)
    page = out.read_text()
    assert "http://" not in page and "https://" not in page
    assert not re.search(r"<script[^>]*\bsrc=", page)
    assert not re.search(r"<link[^>]*\bhref=", page)
    data = json.loads(re.search(r'id="data">(.*?)</script>', page, re.S).group(1))
    assert data["vertices"] == len(bottle_plan.vertices)
    assert data["faces"] == len(bottle_plan.faces)
    assert f"{len(bottle_plan.vertices)} vertices" in page


_HARNESS = r"""
const fs = require('fs');
const page = fs.readFileSync(process.argv[1], 'utf8');
const data = page.match(/<script type="application\/json" id="data">([\s\S]*?)<\/script>/)[1];
const code = page.match(/<script>([\s\S]*?)<\/script>/)[1];
const calls = {draw: [], uniforms: {}};
let n = 0;
const gl = new Proxy({}, {get(t, k) {
  if (k === 'drawElements') return (mode, count) => calls.draw.push(count);
  if (k === 'uniformMatrix4fv') return (loc, tr, m) => { calls.uniforms[loc] = Array.from(m); };
  if (k === 'getUniformLocation') return (p, name) => name;
  if (k === 'getShaderParameter') return () => true;
  if (typeof k === 'string' && k === k.toUpperCase()) return ++n;
  return () => ({});
}});
const el = id => ({textContent: id === 'data' ? data : '', style: {}, clientWidth: 800,
  clientHeight: 600, width: 0, height: 0, addEventListener() {}, getContext: () => gl});
global.document = {getElementById: el};
global.window = {addEventListener() {}};
global.devicePixelRatio = 1;
global.requestAnimationFrame = () => 0;
new Function(code)();
const D = JSON.parse(data);
const b = Buffer.from(D.mesh.pos, 'base64');
const pos = new Float32Array(b.buffer, b.byteOffset, b.length / 4);
const P = calls.uniforms.P, V = calls.uniforms.V;
const mul = (M, v) => [0, 1, 2, 3].map(r => M[r]*v[0] + M[4+r]*v[1] + M[8+r]*v[2] + M[12+r]*v[3]);
let ndc = 0;
for (let i = 0; i < pos.length; i += 3) {
  const c = mul(P, mul(V, [pos[i], pos[i+1], pos[i+2], 1]));
  ndc = Math.max(ndc, Math.abs(c[0] / c[3]), Math.abs(c[1] / c[3]), Math.abs(c[2] / c[3]));
}
console.log(JSON.stringify({draw: calls.draw, ndc: ndc}));
"""


@pytest.mark.skipif(shutil.which("node") is None, reason="needs node to run the viewer's script")
def test_html_viewer_script_runs_and_frames_the_object(bottle_plan, tmp_path):
    out = tmp_path / "plan.html"
    write_html(bottle_plan, out)
    res = subprocess.run(["node", "-e", _HARNESS, str(out)], capture_output=True, text=True,
                         timeout=30)
    assert res.returncode == 0, res.stderr
    info = json.loads(res.stdout)
    # the mesh is drawn whole, then the decorations (solid and see-through)
    assert info["draw"][0] == 3 * len(bottle_plan.faces)
    assert len(info["draw"]) == 3 and info["draw"][1] == info["draw"][2] > 0
    # the initial view shows the whole object
    assert info["ndc"] < 1.0
