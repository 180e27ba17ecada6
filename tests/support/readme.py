"""The README's command table, for the tests that check every command in it."""
from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parents[2] / "README.md"


def readme_commands() -> set[str]:
    """The subcommands named in the README's "Command line" table ("" for bare `snakevhc`)."""
    sec = README.read_text().split("## Command line", 1)[1].split("\n## ", 1)[0]
    found = set()
    for line in sec.splitlines():
        if not line.startswith("| `snakevhc"):
            continue
        cell = re.split(r"(?<!\\)\|", line)[1]  # cells split at unescaped pipes
        for m in re.finditer(r"`snakevhc(?: ([a-z][a-z-]*))?[^`]*`", cell):
            found.add(m.group(1) or "")
    return found
