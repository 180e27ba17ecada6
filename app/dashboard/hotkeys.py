"""The page script: Enter / leaving a field applies it, Esc restores it, Space is E-STOP, and on a
software WebGL renderer the 3D view waits while the panel answers a press.

viser 1.1.1 has no keyboard API and its inputs do not report Enter or blur, but
``gui.add_html`` sets innerHTML, so an ``<img onerror>`` runs this script once in the page.
It only presses the page's own buttons, so every effect still goes through the server's
callbacks. It waits 150 ms before pressing: viser throttles client messages to one per
50 ms and keeps only the newest, so a click sent at once could swallow the last keystroke.

The wait: viser redraws the scene for 250 ms after every scene update, so at a few updates
per second the 3D view draws without pause. On a software renderer (SwiftShader, llvmpipe)
a frame costs 50-400 ms of the page's main thread, which blocks until the frame is read
back, and a press on a tab waits for one or two such frames before the panel is painted.
A press outside the 3D view (or Enter / Esc in a field) holds the 3D view's render loop
(react-three-fiber's ``frameloop``, reached through the scene object viser exposes) until
the page has drawn two frames since the last press and HOLD_MS have passed, at most
HOLD_MAX_MS; scene updates received meanwhile are drawn when it ends. With a hardware
renderer, if that hook is missing, or with ``window.snakevhcHold = false`` (for
measurements), nothing is held.
"""
from __future__ import annotations

import html

APPLY = "Apply (Enter)"
REVERT = "Revert (Esc)"
ESTOP = "E-STOP (Space)"
HOLD_MS = 300       # the 3D view waits at least this long after a press on the panel (software WebGL only)
HOLD_MAX_MS = 1500  # ... and never longer than this in one go

_JS = """
if (!window.__snakevhc) {
  window.__snakevhc = 1;
  const press = (label) => setTimeout(() => {
    const b = [...document.querySelectorAll('button')].find(x => x.textContent.trim() === label);
    if (b && !b.disabled) b.click();
  }, 150);
  // the r3f store of viser's canvas, if the renderer is a software one (else null: nothing is held)
  let soft;
  const store = () => {
    const m = window.__viserMutable;
    const st = m && m.scene && m.scene.__r3f && m.scene.__r3f.root && m.scene.__r3f.root.getState
      ? m.scene.__r3f.root.getState() : null;
    if (!st || typeof st.setFrameloop !== 'function' || !st.gl) return null;
    if (soft === undefined) {
      try {
        const gl = st.gl.getContext();
        const ext = gl.getExtension('WEBGL_debug_renderer_info');
        const name = String(gl.getParameter(ext ? ext.UNMASKED_RENDERER_WEBGL : gl.RENDERER));
        soft = /swiftshader|llvmpipe|softpipe|software/i.test(name);
      } catch (err) { soft = false; }
    }
    return soft ? st : null;
  };
  // One hold at a time. It ends once the page has drawn two frames since the last press and
  // HOLD_MS have passed since it, or HOLD_MAX_MS after it began, whichever comes first.
  let held = false, since = 0, last = 0, painted = false, gen = 0;
  const release = () => {
    held = false;
    const s = store();
    if (s && s.frameloop === 'never') { s.setFrameloop('demand'); s.invalidate(); }
  };
  const check = () => {
    if (!held) return;
    const now = performance.now();
    if (now - since > HOLD_MAX_MS || (painted && now - last >= HOLD_MS)) release();
    else setTimeout(check, 40);
  };
  const hold = () => {
    if (window.snakevhcHold === false) return;  // a switch for measurements: nothing is held
    const st = store();
    if (!st) return;
    const now = performance.now();
    if (!held) {
      if (st.frameloop !== 'demand') return;
      st.setFrameloop('never');
      if (st.internal) st.internal.frames = 0;
      held = true;
      since = now;
      setTimeout(check, 40);
    }
    last = now;
    painted = false;
    const g = ++gen;
    requestAnimationFrame(() => requestAnimationFrame(() => { if (g === gen) painted = true; }));
  };
  const outside3d = (e) => !(e.target && e.target.closest && e.target.closest('canvas'));
  document.addEventListener('pointerdown', (e) => { if (outside3d(e)) hold(); }, true);
  document.addEventListener('click', (e) => { if (outside3d(e)) hold(); }, true);
  const field = (el) => el && el.tagName === 'INPUT' && !el.readOnly
    && (el.type === 'text' || el.type === '') && !el.closest('[role=dialog]');
  document.addEventListener('keydown', (e) => {
    if (field(e.target)) {
      if (e.key === 'Enter') { hold(); press('APPLY'); }
      else if (e.key === 'Escape') { e.stopPropagation(); hold(); press('REVERT'); }
      return;
    }
    const typing = e.target && (e.target.tagName === 'INPUT' || e.target.tagName === 'TEXTAREA'
      || e.target.isContentEditable);
    if (e.key === ' ' && !typing && !e.ctrlKey && !e.altKey && !e.metaKey) {
      e.preventDefault(); e.stopPropagation(); press('ESTOP');
    }
  }, true);
  document.addEventListener('focusout', (e) => { if (field(e.target)) press('APPLY'); }, true);
}
"""
for _name, _value in (("HOLD_MAX_MS", HOLD_MAX_MS), ("HOLD_MS", HOLD_MS), ("'APPLY'", repr(APPLY)),
                     ("'REVERT'", repr(REVERT)), ("'ESTOP'", repr(ESTOP))):
    _JS = _JS.replace(_name, str(_value))


def script_html() -> str:
    """An invisible element whose error handler installs the script (once per page)."""
    js = html.escape(_JS, quote=True)
    return f'<img alt="" style="display:none" src="data:image/png;base64,AA==" onerror="{js}">'
