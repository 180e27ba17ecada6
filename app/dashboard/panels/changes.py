"""Changes tab: the change log (who, robot time, old -> new), undo, return to an earlier set."""
from __future__ import annotations


class ChangesPanel:
    def __init__(self, dash):
        self.dash = dash
        gui = dash.server.gui
        self.to = gui.add_dropdown("Return to the set after change", ("(none yet)",), initial_value="(none yet)",
                                   hint="Choose an entry, then press Return: every value changed since goes back")
        b = gui.add_button("Return to this set")
        b.on_click(dash.safe(self.on_return))
        self.md = gui.add_markdown("No changes yet.")

    def refresh(self):
        log = self.dash.edits.log
        self.dash._set_md(self.md, log.markdown())
        opts = ("#0 (the set this page started with)",) + tuple(
            f"#{c.n} {c.label[:60]}" for c in reversed(log.entries[-40:]))
        if tuple(self.to.options) != opts:
            keep = self.to.value if self.to.value in opts else opts[min(1, len(opts) - 1)]
            self.to.options = opts
            self.to.value = keep

    def on_return(self, ev):
        v = self.to.value
        if not v.startswith("#"):
            return
        n = int(v[1:].split(" ", 1)[0])
        self.dash.edits.return_to(n, ev.client, "Changes")
