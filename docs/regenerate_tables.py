"""Regenerate docs/table3.* and docs/table4.* with `snakevhc reproduce` and put them into the README.

    python docs/regenerate_tables.py [table3] [table4]     # ~1-10 minutes per table

Each table is run once with ``--json`` (docs/tableN.json); docs/tableN.txt is what
``snakevhc reproduce tableN`` prints for it (the same printer), and the README's block after
"`snakevhc reproduce tableN`" is replaced by it. tests/unit/test_readme.py checks all three agree.
"""
from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def readme_block_pattern(table: str) -> re.Pattern:
    """The README's fenced block that follows the paragraph naming `snakevhc reproduce TABLE`."""
    return re.compile(r"(`snakevhc reproduce " + table + r"`[^\n]*(?:\n[^\n`]+)*\n\n```\n)(.*?)(```)", re.S)


def regenerate(table: str) -> float:
    from snakevhc.app.cli.run import format_table
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "snakevhc.app.cli", "reproduce", table, "--json"],
                         check=True, capture_output=True, text=True).stdout
    rep = json.loads(out)
    (ROOT / "docs" / f"{table}.json").write_text(json.dumps(rep, indent=1, allow_nan=False) + "\n")
    text = format_table(rep)
    (ROOT / "docs" / f"{table}.txt").write_text(text)
    readme = ROOT / "README.md"
    src, n = readme_block_pattern(table).subn(lambda m: m.group(1) + text + m.group(3), readme.read_text())
    if n != 1:
        raise SystemExit(f"README: found {n} blocks for `snakevhc reproduce {table}`, expected 1")
    readme.write_text(src)
    return time.perf_counter() - t0


if __name__ == "__main__":
    for t in sys.argv[1:] or ["table3", "table4"]:
        print(f"{t}: {regenerate(t):.0f} s", file=sys.stderr)
