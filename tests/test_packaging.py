"""The package layout: snakevhc.control must not shadow python-control."""
import importlib
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_import_control_is_python_control():
    import control
    assert hasattr(control, "tf") and hasattr(control, "c2d")
    assert "snakevhc" not in (getattr(control, "__file__", None) or "")


def test_import_control_from_repo_root_is_python_control():
    out = subprocess.run([sys.executable, "-c", "import control, sys; print(control.__file__)"],
                         cwd=ROOT, capture_output=True, text=True, check=True).stdout
    assert "site-packages" in out or "dist-packages" in out, out


def test_namespace_imports():
    for mod in ("snakevhc.sim", "snakevhc.control.vhc", "snakevhc.control.paths", "snakevhc.app.cli",
                "snakevhc.static"):
        importlib.import_module(mod)


def test_builtin_scenarios_ship():
    from snakevhc.app.scenario import builtin_names
    assert {"paper-circle", "paper-line", "paper-line-pd"} <= set(builtin_names())
