"""Markers by folder (unit, process, browser) and the shared helpers of tests/support."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))  # `import support.procs` under --import-mode=importlib

FOLDER_MARKS = {"unit": pytest.mark.unit, "process": pytest.mark.process, "browser": pytest.mark.browser}


def pytest_collection_modifyitems(config, items):
    for item in items:
        rel = Path(str(item.fspath)).relative_to(HERE)
        mark = FOLDER_MARKS.get(rel.parts[0])
        if mark is not None:
            item.add_marker(mark)
