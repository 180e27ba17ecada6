"""Page scripts: viser has no API for client code, but ``gui.add_html`` sets innerHTML, so the
error handler of an invisible ``<img>`` runs a script in the page. Only our own constant text
goes in here, never user text."""
from __future__ import annotations

import html


def script_element(js: str) -> str:
    """An invisible element whose error handler runs js (each time the element is mounted: the
    script itself must guard against installing twice)."""
    return f'<img alt="" style="display:none" src="data:image/png;base64,AA==" onerror="{html.escape(js, quote=True)}">'
