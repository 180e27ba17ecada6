"""The page script of the scene: the ground coordinates under the pointer and a scale bar.

viser 1.1.1 reports clicks but not pointer motion, so this runs in the page and never asks the
server: on each pointer move over the scene canvas (at most once per animation frame, and 5
times a second while the pointer rests there, for zoom and pan; nothing while it is elsewhere)
it casts the ray through the pointer's pixel exactly as viser does for a click — normalised
device coordinates ``(2 (px + 0.5) / width - 1, 1 - 2 (py + 0.5) / height)``, unprojected
through the three.js camera, then into the world frame by the inverse of the scene root's
transform (the +z-up rotation) — and meets it with the ground z = 0. So the readout is the
point a click at that pixel adds in draw mode (the server computes it from viser's click ray
with :func:`snakevhc.app.dashboard.drawing.ground_hit`).

The camera and canvas come from ``window.__viserMutable``, the viewer state the viser client
exposes on ``window`` (for its own end-to-end tests). A viser client without it shows neither
readout nor bar, and the browser test fails.

Shown: ``x = … m  y = … m`` beside the pointer, with as many decimals as one pixel resolves
(mm when zoomed in, cm at the default view, never finer than 0.1 mm), and the size of one pixel
on the ground there; a scale bar (1, 2 or 5 × 10^k m, about 100 px long, measured at the view
centre) at the bottom left. Both hide when the pointer leaves the canvas or the view centre
misses the ground.
"""
from __future__ import annotations

from snakevhc.app.dashboard.pagejs import script_element

TIP_ID = "snakevhc-cursor"
BAR_ID = "snakevhc-scale"

_JS = """
if (!window.__snakevhcCursor) {
  window.__snakevhcCursor = 1;
  const css = 'position:fixed;z-index:300;pointer-events:none;display:none;color:#111;'
    + 'font:12px/1.35 ui-monospace,Menlo,Consolas,monospace;background:rgba(255,255,255,0.88);'
    + 'border:1px solid #999;border-radius:3px;padding:2px 6px;white-space:pre';
  const box = (id) => { const d = document.createElement('div'); d.id = id; d.style.cssText = css;
    document.body.appendChild(d); return d; };
  const tip = box('TIP_ID'), bar = box('BAR_ID');
  const rule = document.createElement('div'), label = document.createElement('div');
  rule.style.cssText = 'height:4px;background:#111;margin:2px 0';
  label.style.textAlign = 'center';
  bar.append(rule, label);
  const viewer = () => { const m = window.__viserMutable;
    return m && m.camera && m.canvas && m.canvas.isConnected ? m : null; };
  const apply = (e, x, y, z) => { const w = e[3] * x + e[7] * y + e[11] * z + e[15];
    return [(e[0] * x + e[4] * y + e[8] * z + e[12]) / w, (e[1] * x + e[5] * y + e[9] * z + e[13]) / w,
            (e[2] * x + e[6] * y + e[10] * z + e[14]) / w]; };
  const ground = (m, px, py) => {
    const c = m.camera, cv = m.canvas;
    const nx = 2 * (px + 0.5) / cv.clientWidth - 1, ny = 1 - 2 * (py + 0.5) / cv.clientHeight;
    const M = c.matrixWorld.elements;
    const q = apply(M, ...apply(c.projectionMatrixInverse.elements, nx, ny, 0.5));
    const root = m.nodeRefFromName && m.nodeRefFromName[''];
    const Rw = root ? root.matrixWorld.elements : [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1];
    const world = (v, t) => [0, 1, 2].map((i) => Rw[4 * i] * (v[0] - t[0]) + Rw[4 * i + 1] * (v[1] - t[1])
      + Rw[4 * i + 2] * (v[2] - t[2]));
    const o = world([M[12], M[13], M[14]], [Rw[12], Rw[13], Rw[14]]);
    const d = world([q[0] - M[12], q[1] - M[13], q[2] - M[14]], [0, 0, 0]);
    if (!(Math.abs(d[2]) > 1e-12)) return null;
    const s = -o[2] / d[2];
    if (!(s > 0)) return null;
    const x = o[0] + s * d[0], y = o[1] + s * d[1];
    return Math.abs(x) < 1e4 && Math.abs(y) < 1e4 ? [x, y] : null;
  };
  const pixel = (m, px, py, p) => {
    const a = ground(m, px + 1, py), b = ground(m, px, py + 1);
    return a && b ? Math.max(Math.hypot(a[0] - p[0], a[1] - p[1]), Math.hypot(b[0] - p[0], b[1] - p[1])) : null;
  };
  const length = (v) => v >= 1 ? (+v.toPrecision(3)) + ' m' : v >= 0.01 ? (+(100 * v).toPrecision(3)) + ' cm'
    : (+(1000 * v).toPrecision(3)) + ' mm';
  const fixed = (v, n) => (Math.abs(v) < 0.5 * Math.pow(10, -n) ? 0 : v).toFixed(n);
  const shown = {};
  const put = (el, key, value, set) => { if (shown[key] !== value) { shown[key] = value; set(el, value); } };
  const text = (el, v) => { el.textContent = v; };
  const style = (prop) => (el, v) => { el.style[prop] = v; };
  let at = null, queued = false;
  const update = () => {
    queued = false;
    const m = viewer();
    if (!m) { put(tip, 'tip', 'none', style('display')); put(bar, 'bar', 'none', style('display')); return; }
    const r = m.canvas.getBoundingClientRect();
    const cx = Math.floor(r.width / 2), cy = Math.floor(r.height / 2), c = ground(m, cx, cy);
    const pc = c && pixel(m, cx, cy, c);
    if (pc) {
      const raw = 100 * pc, k = Math.floor(Math.log10(raw)), f = raw / Math.pow(10, k);
      const L = (f < 1.5 ? 1 : f < 3.5 ? 2 : f < 7.5 ? 5 : 10) * Math.pow(10, k);
      put(rule, 'w', Math.round(L / pc) + 'px', style('width'));
      put(label, 'l', length(L), text);
      put(bar, 'x', (r.left + 70) + 'px', style('left'));
      put(bar, 'y', (r.bottom - 44) + 'px', style('top'));
      put(bar, 'bar', 'block', style('display'));
    } else {
      put(bar, 'bar', 'none', style('display'));
    }
    const p = at && ground(m, at[0] - r.left, at[1] - r.top);
    const pp = p && pixel(m, at[0] - r.left, at[1] - r.top, p);
    if (!pp) { put(tip, 'tip', 'none', style('display')); return; }
    const n = Math.min(4, Math.max(1, Math.ceil(-Math.log10(pp) - 1e-9)));
    put(tip, 't', 'x = ' + fixed(p[0], n) + ' m  y = ' + fixed(p[1], n) + ' m\\n1 px \\u2248 ' + length(pp), text);
    put(tip, 'tip', 'block', style('display'));
    const left = at[0] + 16 + tip.offsetWidth < window.innerWidth ? at[0] + 16 : at[0] - 12 - tip.offsetWidth;
    const top = at[1] + 18 + tip.offsetHeight < window.innerHeight ? at[1] + 18 : at[1] - 10 - tip.offsetHeight;
    put(tip, 'x', left + 'px', style('left'));
    put(tip, 'y', top + 'px', style('top'));
  };
  const later = () => { if (!queued) { queued = true; requestAnimationFrame(update); } };
  document.addEventListener('pointermove', (e) => { const m = viewer();
    at = m && e.target === m.canvas ? [e.clientX, e.clientY] : null; later(); }, { capture: true, passive: true });
  document.addEventListener('pointerout', (e) => { if (!e.relatedTarget) { at = null; later(); } }, true);
  window.addEventListener('blur', () => { at = null; later(); });
  window.addEventListener('resize', later);
  // zoom and pan move the ground under a resting pointer; idle (pointer elsewhere, bar drawn) costs nothing
  setInterval(() => { if (at || shown.bar !== 'block') later(); }, 200);
}
""".replace("TIP_ID", TIP_ID).replace("BAR_ID", BAR_ID)


def script_html() -> str:
    """An invisible element that installs the readout and the scale bar (once per page)."""
    return script_element(_JS)
