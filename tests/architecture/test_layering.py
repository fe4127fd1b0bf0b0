"""The pure packages import no clock, thread, socket, python-can or global randomness (DESIGN 2)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PURE_PACKAGES = ("epos", "canopen_dict", "plant")
FORBIDDEN = {"time", "threading", "asyncio", "random", "socket", "can", "multiprocessing", "subprocess", "signal", "selectors"}
# Only these modules may import the canopen library (DESIGN 2, STYLE 4.3).
CANOPEN_ALLOWED = {"canopen_dict/loader.py"}


def _imports(path: Path) -> list[tuple[str, int]]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found: list[tuple[str, int]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.extend((alias.name, node.lineno) for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.module, node.lineno))
    return found


def _pure_modules() -> list[Path]:
    return sorted(p for pkg in PURE_PACKAGES for p in (ROOT / pkg).rglob("*.py"))


def test_pure_packages_exist() -> None:
    # Guards the scan below against silently scanning nothing.
    assert len(_pure_modules()) > 10


@pytest.mark.parametrize("path", _pure_modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_pure_module_imports_no_io(path: Path) -> None:
    rel = str(path.relative_to(ROOT))
    for name, line in _imports(path):
        top = name.split(".")[0]
        assert top not in FORBIDDEN, f"{rel}:{line} imports {name}"
        if top == "canopen":
            assert rel in CANOPEN_ALLOWED, f"{rel}:{line} imports canopen"
        if top == "numpy" and name.startswith("numpy.random"):
            raise AssertionError(f"{rel}:{line} imports numpy.random (global randomness)")


@pytest.mark.parametrize("path", _pure_modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_pure_module_uses_no_global_numpy_random(path: Path) -> None:
    text = path.read_text(encoding="utf-8")
    assert "np.random." not in text and "numpy.random" not in text, str(path.relative_to(ROOT))


def test_scanner_catches_a_forbidden_import(tmp_path: Path) -> None:
    bad = tmp_path / "bad.py"
    bad.write_text("import time\nfrom can import Message\nimport os.path\n")
    names = {n for n, _ in _imports(bad)}
    assert {"time", "can"} <= names


def _all_modules() -> list[Path]:
    return sorted(p for pkg in ("epos", "canopen_dict", "plant", "hil") for p in (ROOT / pkg).rglob("*.py"))


# python-can stays at the edge (DESIGN 5, STYLE 4.3): the bus adapters and the trace writer.
CAN_ALLOWED_PREFIXES = ("hil/bus/", "hil/recorder.py")
CANOPEN_ALLOWED_PREFIXES = ("hil/host/", "hil/commission/", "hil/demo.py", "canopen_dict/loader.py")


@pytest.mark.parametrize("path", _all_modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_python_can_and_canopen_only_at_the_edge(path: Path) -> None:
    rel = str(path.relative_to(ROOT))
    for name, line in _imports(path):
        top = name.split(".")[0]
        if top == "can":
            assert rel.startswith(CAN_ALLOWED_PREFIXES), f"{rel}:{line} imports python-can"
        if top == "canopen":
            assert rel.startswith(CANOPEN_ALLOWED_PREFIXES), f"{rel}:{line} imports canopen"
