"""The page script: Enter / leaving a field applies it, Esc restores it, Space is E-STOP.

viser 1.1.1 has no keyboard API and its inputs do not report Enter or blur, but
``gui.add_html`` sets innerHTML, so an ``<img onerror>`` runs this script once in the page.
It only presses the page's own buttons, so every effect still goes through the server's
callbacks. It waits 150 ms before pressing: viser throttles client messages to one per
50 ms and keeps only the newest, so a click sent at once could swallow the last keystroke.
"""
from __future__ import annotations

import html

APPLY = "Apply (Enter)"
REVERT = "Revert (Esc)"
ESTOP = "E-STOP (Space)"

_JS = """
if (!window.__snakevhc) {
  window.__snakevhc = 1;
  const press = (label) => setTimeout(() => {
    const b = [...document.querySelectorAll('button')].find(x => x.textContent.trim() === label);
    if (b && !b.disabled) b.click();
  }, 150);
  const field = (el) => el && el.tagName === 'INPUT' && !el.readOnly
    && (el.type === 'text' || el.type === '') && !el.closest('[role=dialog]');
  document.addEventListener('keydown', (e) => {
    if (field(e.target)) {
      if (e.key === 'Enter') { press('APPLY'); }
      else if (e.key === 'Escape') { e.stopPropagation(); press('REVERT'); }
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
""".replace("'APPLY'", repr(APPLY)).replace("'REVERT'", repr(REVERT)).replace("'ESTOP'", repr(ESTOP))


def script_html() -> str:
    """An invisible element whose error handler installs the script (once per page)."""
    js = html.escape(_JS, quote=True)
    return f'<img alt="" style="display:none" src="data:image/png;base64,AA==" onerror="{js}">'
