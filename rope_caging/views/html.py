"""A self-contained interactive 3-D view of a plan: one HTML file, inline WebGL2, no network.

The object is shaded by the field (blue -> red, with isolines); rings are tubes lying on the
surface; grasps are the hand frame (x red, y green, z blue), finger lines and finger-tip balls;
critical points are balls coloured by kind. Parts hidden behind the object show through faintly.
Mouse: drag to orbit, wheel to zoom, right-drag or shift-drag to pan; keys: m (mesh on/off),
r (reset view).
"""
from __future__ import annotations

import base64
import html
import json
import math
from pathlib import Path

import numpy as np

from .render import AXIS_COLORS, FIELD_CMAP, KIND_STYLE, RING_COLORS, RING_LEGEND, \
    TIP_COLOR, plan_title, ring_color, scene_points, vertex_normals, view_basis
from ..model.results import Plan


def _rgb(hex_color: str) -> np.ndarray:
    h = hex_color.lstrip("#")
    return np.array([int(h[i:i + 2], 16) / 255.0 for i in (0, 2, 4)])


def _b64(a: np.ndarray, dtype: str) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype=dtype).tobytes()).decode("ascii")


class _Parts:
    """Decoration triangles (tubes and balls) with their own normals and colours."""

    def __init__(self) -> None:
        self.v: list[np.ndarray] = []
        self.n: list[np.ndarray] = []
        self.c: list[np.ndarray] = []
        self.f: list[np.ndarray] = []
        self.count = 0

    def add(self, v: np.ndarray, n: np.ndarray, f: np.ndarray, color: np.ndarray) -> None:
        self.v.append(v)
        self.n.append(n)
        self.c.append(np.tile(color, (len(v), 1)))
        self.f.append(f + self.count)
        self.count += len(v)

    def tube(self, poly: np.ndarray, radius: float, color: np.ndarray, closed: bool,
             sides: int = 8) -> None:
        """A tube of ``radius`` [m] along a polyline (rotation-minimising frames)."""
        p = np.asarray(poly, dtype=np.float64)
        if closed:
            p = np.vstack([p, p[:1]])
        if len(p) < 2:
            return
        t = np.gradient(p, axis=0)
        if closed:
            t[0] = t[-1] = p[1] - p[-2]
        t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-300)
        a = np.cross(t[0], np.eye(3)[int(np.argmin(np.abs(t[0])))])
        a /= np.linalg.norm(a)
        frames = []
        for ti in t:  # carry the frame along by projection (keeps it from twisting)
            a = a - ti * (a @ ti)
            a /= max(np.linalg.norm(a), 1e-300)
            frames.append((a, np.cross(ti, a)))
        ang = np.linspace(0.0, 2 * math.pi, sides, endpoint=False)
        nrm = np.array([[math.cos(q) * u + math.sin(q) * w for q in ang] for u, w in frames])
        verts = p[:, None, :] + radius * nrm
        m = len(p)
        i, j = np.meshgrid(np.arange(m - 1), np.arange(sides), indexing="ij")
        a0 = i * sides + j
        a1 = i * sides + (j + 1) % sides
        b0, b1 = a0 + sides, a1 + sides
        faces = np.vstack([np.column_stack([a0.ravel(), b0.ravel(), a1.ravel()]),
                           np.column_stack([a1.ravel(), b0.ravel(), b1.ravel()])])
        self.add(verts.reshape(-1, 3), nrm.reshape(-1, 3), faces, color)

    def ball(self, center: np.ndarray, radius: float, color: np.ndarray) -> None:
        u = _UNIT_BALL
        self.add(center + radius * u[0], u[0], u[1], color)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        if not self.v:
            return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3), int)
        return np.vstack(self.v), np.vstack(self.n), np.vstack(self.c), np.vstack(self.f)


def _unit_ball() -> tuple[np.ndarray, np.ndarray]:
    """Icosahedron subdivided once onto the unit sphere (42 vertices, 80 faces)."""
    g = (1 + 5 ** 0.5) / 2
    v = np.array([[-1, g, 0], [1, g, 0], [-1, -g, 0], [1, -g, 0], [0, -1, g], [0, 1, g],
                  [0, -1, -g], [0, 1, -g], [g, 0, -1], [g, 0, 1], [-g, 0, -1], [-g, 0, 1]], float)
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9],
                  [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2],
                  [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10],
                  [8, 6, 7], [9, 8, 1]])
    verts = [x / np.linalg.norm(x) for x in v]
    mid: dict[tuple[int, int], int] = {}

    def midpoint(a: int, b: int) -> int:
        key = (min(a, b), max(a, b))
        if key not in mid:
            p = verts[a] + verts[b]
            verts.append(p / np.linalg.norm(p))
            mid[key] = len(verts) - 1
        return mid[key]

    out = []
    for a, b, c in f.tolist():
        ab, bc, ca = midpoint(a, b), midpoint(b, c), midpoint(c, a)
        out += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
    return np.array(verts), np.array(out)


_UNIT_BALL = _unit_ball()


def _decorations(plan: Plan, diag: float) -> _Parts:
    parts = _Parts()
    tube = 0.0035 * diag
    for ring in plan.rings:
        pts = np.asarray(ring.points, dtype=np.float64)
        nrm = np.asarray(ring.normals, dtype=np.float64)
        if len(pts) < 2:
            continue
        if nrm.shape == pts.shape:
            pts = pts - (tube + 0.001 * diag) * nrm  # normals point inwards: lift outwards
        parts.tube(pts, tube, _rgb(ring_color(ring)), closed=True)
    axis_len = 0.07 * diag
    for g in plan.grasps:
        p = np.asarray(g.position, dtype=np.float64)
        rot = np.asarray(g.rotation, dtype=np.float64)
        for k in range(3):
            parts.tube(np.vstack([p, p + axis_len * rot[:, k]]), 0.6 * tube, _rgb(AXIS_COLORS[k]),
                       closed=False, sides=6)
        parts.ball(p, 1.3 * tube, np.array([0.1, 0.1, 0.1]))
        for tip in np.asarray(g.fingertips, dtype=np.float64).reshape(-1, 3):
            parts.tube(np.vstack([p, tip]), 0.35 * tube, np.array([0.3, 0.3, 0.3]), closed=False,
                       sides=5)
            parts.ball(tip, 2.0 * tube, _rgb(TIP_COLOR))
    v = np.asarray(plan.vertices, dtype=np.float64)
    for c in plan.critical_points:
        style = KIND_STYLE.get(c.kind)
        if style is not None and 0 <= c.vertex < len(v):
            parts.ball(v[c.vertex], 3.0 * tube, _rgb(style[1]))
    return parts


def _payload(plan: Plan) -> dict:
    from matplotlib import colormaps

    v = np.asarray(plan.vertices, dtype=np.float64)
    f = np.asarray(plan.faces, dtype=np.int64)
    _, vn = vertex_normals(v, f)
    lo_b, hi_b = v.min(axis=0), v.max(axis=0)
    diag = float(np.linalg.norm(hi_b - lo_b))
    values = plan.field.values if plan.field is not None else None
    cmap = colormaps[FIELD_CMAP]
    if values is not None and len(values) == len(v):
        lo, hi = float(np.min(values)), float(np.max(values))
        t = (np.asarray(values, dtype=np.float64) - lo) / (hi - lo) if hi > lo else np.zeros(len(v))
        col = cmap(np.clip(t, 0, 1))[:, :3]
    else:
        lo = hi = 0.0
        t = np.full(len(v), -1.0)
        col = np.tile([0.75, 0.75, 0.78], (len(v), 1))
    dv, dn, dc, df = _decorations(plan, diag).arrays()
    up = np.asarray(plan.up if plan.up is not None else [0, 0, 1], dtype=np.float64)
    basis = view_basis(up, 0.0, 0.0)  # rows: right, up, back at azimuth 0
    # frame the whole scene: hands stand off the object
    scene = scene_points(plan)
    center = 0.5 * (scene.min(axis=0) + scene.max(axis=0))
    radius = float(np.linalg.norm(scene - center, axis=1).max())
    # float32 positions relative to the centre keep precision for far-away frames
    return {
        "vertices": int(len(v)), "faces": int(len(f)),
        "center": center.tolist(), "radius": radius,
        "up": (up / np.linalg.norm(up)).tolist(), "fwd": (-basis[2]).tolist(),
        "side": np.cross(-basis[2], up / np.linalg.norm(up)).tolist(),
        "mesh": {"pos": _b64(v - center, "<f4"), "nrm": _b64(vn, "<f4"),
                 "col": _b64(np.round(col * 255), "u1"), "val": _b64(t, "<f4"),
                 "idx": _b64(f, "<u4")},
        "deco": {"pos": _b64(dv - center if len(dv) else dv, "<f4"), "nrm": _b64(dn, "<f4"),
                 "col": _b64(np.round(dc * 255), "u1"), "val": _b64(np.full(len(dv), -1.0), "<f4"),
                 "idx": _b64(df, "<u4")},
        "field": [lo, hi],
        "gradient": ", ".join(
            "rgb({},{},{})".format(*(int(round(255 * x)) for x in cmap(s)[:3]))
            for s in np.linspace(0, 1, 9)),
    }


_JS = r"""
const D = JSON.parse(document.getElementById('data').textContent);
const cv = document.getElementById('c');
const gl = cv.getContext('webgl2', {antialias: true});
if (!gl) { document.getElementById('info').textContent = 'WebGL2 is not available in this browser.'; throw 0; }
function bytes(s) { const b = atob(s), u = new Uint8Array(b.length); for (let i = 0; i < b.length; i++) u[i] = b.charCodeAt(i); return u.buffer; }
const VS = `#version 300 es
in vec3 pos; in vec3 nrm; in vec3 col; in float val;
uniform mat4 P, V;
out vec3 vN; out vec3 vC; out vec3 vP; out float vT;
void main() { vec4 p = V * vec4(pos, 1.0); vP = p.xyz; vN = mat3(V) * nrm; vC = col; vT = val; gl_Position = P * p; }`;
const FS = `#version 300 es
precision highp float;
in vec3 vN; in vec3 vC; in vec3 vP; in float vT;
uniform float alpha; uniform float levels;
out vec4 o;
void main() {
  vec3 n = normalize(vN);
  vec3 fn = normalize(cross(dFdx(vP), dFdy(vP)));
  if (dot(n, fn) < 0.82) n = fn;            // across creases use the face's own normal
  if (dot(n, -vP) < 0.0) n = -n;
  float lam = 0.38 + 0.62 * max(dot(n, normalize(vec3(-0.35, 0.55, 0.76))), 0.0);
  vec3 c = vC * lam;
  if (vT >= 0.0) {                           // isolines of the field
    float t = vT * levels, w = fwidth(t);
    if (abs(fract(t + 0.5) - 0.5) < 0.7 * w) c *= 0.72;
  }
  o = vec4(c, alpha);
}`;
function shader(type, src) { const s = gl.createShader(type); gl.shaderSource(s, src); gl.compileShader(s);
  if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw gl.getShaderInfoLog(s); return s; }
const prog = gl.createProgram();
gl.attachShader(prog, shader(gl.VERTEX_SHADER, VS)); gl.attachShader(prog, shader(gl.FRAGMENT_SHADER, FS));
gl.linkProgram(prog); gl.useProgram(prog);
const U = n => gl.getUniformLocation(prog, n);
function upload(part) {
  const vao = gl.createVertexArray(); gl.bindVertexArray(vao);
  const attr = (name, data, size, type, norm) => { const b = gl.createBuffer(); gl.bindBuffer(gl.ARRAY_BUFFER, b);
    gl.bufferData(gl.ARRAY_BUFFER, data, gl.STATIC_DRAW); const l = gl.getAttribLocation(prog, name);
    gl.enableVertexAttribArray(l); gl.vertexAttribPointer(l, size, type, norm, 0, 0); };
  attr('pos', bytes(part.pos), 3, gl.FLOAT, false); attr('nrm', bytes(part.nrm), 3, gl.FLOAT, false);
  attr('col', bytes(part.col), 3, gl.UNSIGNED_BYTE, true); attr('val', bytes(part.val), 1, gl.FLOAT, false);
  const idx = new Uint32Array(bytes(part.idx)); const ib = gl.createBuffer();
  gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, ib); gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, idx, gl.STATIC_DRAW);
  return {vao: vao, n: idx.length};
}
const mesh = upload(D.mesh), deco = upload(D.deco);
// camera: orbit about the object's up axis
const up = D.up, fwd = D.fwd, side = D.side;
let az, el, dist, pan, showMesh = true;
function reset() { az = 0.35; el = 0.3; dist = 3.0 * D.radius; pan = [0, 0]; }
reset();
const sub = (a, b) => [a[0]-b[0], a[1]-b[1], a[2]-b[2]], dot = (a, b) => a[0]*b[0]+a[1]*b[1]+a[2]*b[2];
const cross = (a, b) => [a[1]*b[2]-a[2]*b[1], a[2]*b[0]-a[0]*b[2], a[0]*b[1]-a[1]*b[0]];
const unit = a => { const l = Math.hypot(a[0], a[1], a[2]); return [a[0]/l, a[1]/l, a[2]/l]; };
function viewMatrix() {
  const ca = Math.cos(az), sa = Math.sin(az), ce = Math.cos(el), se = Math.sin(el);
  const look = [0, 1, 2].map(i => ce * (ca * fwd[i] + sa * side[i]) - se * up[i]);  // camera -> object
  const r = unit(cross(look, up)), u = cross(r, look);
  const tgt = [0, 1, 2].map(i => -pan[0] * r[i] - pan[1] * u[i]);
  const eye = [0, 1, 2].map(i => tgt[i] - dist * look[i]);
  return [r[0], u[0], -look[0], 0, r[1], u[1], -look[1], 0, r[2], u[2], -look[2], 0,
          -dot(r, eye), -dot(u, eye), dot(look, eye), 1];
}
function projMatrix() {
  const f = 1 / Math.tan(0.35), a = cv.width / cv.height, n = dist * 0.05, fa = dist * 4 + 4 * D.radius;
  return [f / a, 0, 0, 0, 0, f, 0, 0, 0, 0, (fa + n) / (n - fa), -1, 0, 0, 2 * fa * n / (n - fa), 0];
}
function draw() {
  const w = cv.clientWidth * devicePixelRatio, h = cv.clientHeight * devicePixelRatio;
  if (cv.width !== w || cv.height !== h) { cv.width = w; cv.height = h; }
  gl.viewport(0, 0, cv.width, cv.height); gl.clearColor(1, 1, 1, 1);
  gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
  gl.uniformMatrix4fv(U('P'), false, projMatrix()); gl.uniformMatrix4fv(U('V'), false, viewMatrix());
  gl.uniform1f(U('levels'), 17.0);
  gl.enable(gl.DEPTH_TEST); gl.disable(gl.BLEND); gl.uniform1f(U('alpha'), 1.0);
  if (showMesh) { gl.bindVertexArray(mesh.vao); gl.drawElements(gl.TRIANGLES, mesh.n, gl.UNSIGNED_INT, 0); }
  gl.bindVertexArray(deco.vao);
  gl.drawElements(gl.TRIANGLES, deco.n, gl.UNSIGNED_INT, 0);
  // what the object hides shows through faintly
  gl.disable(gl.DEPTH_TEST); gl.enable(gl.BLEND); gl.blendFunc(gl.SRC_ALPHA, gl.ONE_MINUS_SRC_ALPHA);
  gl.uniform1f(U('alpha'), 0.22); gl.drawElements(gl.TRIANGLES, deco.n, gl.UNSIGNED_INT, 0);
}
let drag = null;
cv.addEventListener('contextmenu', e => e.preventDefault());
cv.addEventListener('mousedown', e => { drag = {x: e.clientX, y: e.clientY, pan: e.button === 2 || e.shiftKey}; });
window.addEventListener('mouseup', () => { drag = null; });
window.addEventListener('mousemove', e => {
  if (!drag) return;
  const dx = e.clientX - drag.x, dy = e.clientY - drag.y; drag.x = e.clientX; drag.y = e.clientY;
  if (drag.pan) { const s = 2 * dist * Math.tan(0.35) / cv.clientHeight; pan[0] += dx * s; pan[1] -= dy * s; }
  else { az -= dx * 0.01; el = Math.max(-1.55, Math.min(1.55, el + dy * 0.01)); }
  requestAnimationFrame(draw);
});
cv.addEventListener('wheel', e => { e.preventDefault(); dist *= Math.exp(e.deltaY * 0.001); requestAnimationFrame(draw); }, {passive: false});
window.addEventListener('keydown', e => { if (e.key === 'm') showMesh = !showMesh; if (e.key === 'r') reset(); requestAnimationFrame(draw); });
window.addEventListener('resize', () => requestAnimationFrame(draw));
document.getElementById('bar').style.background = 'linear-gradient(to top, ' + D.gradient + ')';
document.getElementById('lo').textContent = D.field[0].toFixed(3);
document.getElementById('hi').textContent = D.field[1].toFixed(3) + ' m';
draw();
"""


def _legend() -> str:
    items = [(RING_COLORS[k], label) for k, label in RING_LEGEND]
    items += [(AXIS_COLORS[0], "hand x (approach)"),
             (AXIS_COLORS[1], "hand y"), (AXIS_COLORS[2], "hand z"), (TIP_COLOR, "finger tip")]
    items += [(c, label) for _m, c, label in KIND_STYLE.values()]
    return " ".join(f'<span><i style="background:{c}"></i>{html.escape(t)}</span>'
                    for c, t in items)


def write_html(plan: Plan, path: str | Path) -> None:
    """Write one self-contained HTML file (inline WebGL2 viewer and data) showing the plan."""
    data = json.dumps(_payload(plan), separators=(",", ":")).replace("</", "<\\/")
    title = html.escape(plan_title(plan))
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<style>
html, body {{ margin: 0; height: 100%; font: 13px sans-serif; background: #fff; overflow: hidden; }}
#c {{ width: 100%; height: 100%; display: block; }}
#info {{ position: absolute; top: 6px; left: 10px; right: 90px; }}
#legend {{ position: absolute; bottom: 8px; left: 10px; }}
#legend span {{ margin-right: 12px; white-space: nowrap; }}
#legend i {{ display: inline-block; width: 11px; height: 11px; margin-right: 4px;
            border: 1px solid #333; vertical-align: -1px; }}
#scale {{ position: absolute; right: 18px; top: 60px; bottom: 60px; width: 60px; }}
#bar {{ position: absolute; left: 0; top: 0; bottom: 0; width: 14px; border: 1px solid #333; }}
#hi, #lo, #lab {{ position: absolute; left: 20px; font-size: 11px; }}
#hi {{ top: -2px; }} #lo {{ bottom: -2px; }} #lab {{ top: 45%; }}
</style></head>
<body>
<canvas id="c"></canvas>
<div id="info"><b>{title}</b><br>drag: orbit &middot; wheel: zoom &middot; right/shift-drag: pan
&middot; m: mesh on/off &middot; r: reset</div>
<div id="scale"><div id="bar"></div><span id="hi"></span><span id="lab">AGD</span><span id="lo"></span></div>
<div id="legend">{_legend()}</div>
<script type="application/json" id="data">{data}</script>
<script>{_JS}</script>
</body></html>
"""
    Path(path).write_text(page, encoding="utf-8")
