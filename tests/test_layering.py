"""Imports point downward only (DESIGN.md): checked on the source with ``ast``."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "src" / "ardrone_autoland"

# estimation and control: numpy-only pure code, below everything with I/O.
_NUMERIC_CORE = (
    "asyncio",
    "socket",
    "time",
    "cv2",
    "av",
    "ardrone_autoland.cli",
    "ardrone_autoland.transport",
    "ardrone_autoland.drone",
    "ardrone_autoland.mission",
    "ardrone_autoland.sim",
    "ardrone_autoland.groundstation",
    "ardrone_autoland.bench",
)

# Layers whose rule is about what runs: an import for annotations only is allowed (the
# core names vision's MarkerObservation in its signatures, never loads OpenCV).
_RUNTIME_ONLY = {"groundstation"}

# layer -> modules it must never import (prefix match)
FORBIDDEN: dict[str, tuple[str, ...]] = {
    "protocol": (
        "asyncio",
        "socket",
        "time",
        "numpy",
        "cv2",
        "av",
        "structlog",
        "click",
        "ardrone_autoland.transport",
        "ardrone_autoland.drone",
        "ardrone_autoland.mission",
        "ardrone_autoland.cli",
        "ardrone_autoland.sim",
        "ardrone_autoland.vision",
    ),
    "vision": (
        "asyncio",
        "socket",
        "time",
        "ardrone_autoland.cli",
        "ardrone_autoland.transport",
        "ardrone_autoland.drone",
        "ardrone_autoland.mission",
        "ardrone_autoland.sim",
    ),
    "estimation": (*_NUMERIC_CORE, "ardrone_autoland.protocol"),
    # Wire conversions belong to the adapters (wire.py), not to the controller.
    "control": (*_NUMERIC_CORE, "ardrone_autoland.protocol", "ardrone_autoland.wire"),
    # The ground-station core: pure, time passed in; the adapters own every channel.
    "groundstation": (
        *(p for p in _NUMERIC_CORE if p != "ardrone_autoland.groundstation"),
        "threading",
        "concurrent",
        "structlog",
        "ardrone_autoland.clock",
        "ardrone_autoland.vision",
        "ardrone_autoland.recorder",
    ),
    # The simulator is the drone: a fake built on the client's own code would share its
    # bugs, so it never imports the ground station or anything of the client's.
    "sim": (
        "ardrone_autoland.transport",
        "ardrone_autoland.drone",
        "ardrone_autoland.mission",
        "ardrone_autoland.cli",
        "ardrone_autoland.control",
        "ardrone_autoland.estimation",
        "ardrone_autoland.groundstation",
        "ardrone_autoland.bench",
        "ardrone_autoland.wire",
    ),
    # The virtual-time adapter flies the core, not the asyncio client.
    "bench": (
        "asyncio",
        "socket",
        "ardrone_autoland.transport",
        "ardrone_autoland.drone",
        "ardrone_autoland.mission",
        "ardrone_autoland.cli",
    ),
    # H.264 decode and encode: codecs over PyAV, below every adapter.
    "h264": (
        "asyncio",
        "socket",
        "ardrone_autoland.transport",
        "ardrone_autoland.drone",
        "ardrone_autoland.mission",
        "ardrone_autoland.cli",
        "ardrone_autoland.sim",
        "ardrone_autoland.bench",
        "ardrone_autoland.groundstation",
    ),
    "errors.py": ("ardrone_autoland", "numpy", "asyncio"),
    "geometry.py": ("asyncio", "socket", "time", "cv2", "ardrone_autoland.cli"),
}


def _type_only(tree: ast.AST) -> set[ast.AST]:
    """The nodes inside ``if TYPE_CHECKING:`` blocks: imports for annotations only."""
    nodes: set[ast.AST] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            for child in node.body:
                nodes.update(ast.walk(child))
    return nodes


def _imports(path: Path, *, runtime_only: bool = False) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    skip = _type_only(tree) if runtime_only else set()
    names: set[str] = set()
    for node in ast.walk(tree):
        if node in skip:
            continue
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def _files(layer: str) -> list[Path]:
    target = PKG / layer
    return [target] if target.is_file() else sorted(target.rglob("*.py"))


@pytest.mark.parametrize("layer", sorted(FORBIDDEN))
def test_layer_imports_point_downward(layer: str) -> None:
    files = _files(layer)
    assert files, f"layer {layer} has no source files"
    bad = [
        f"{f.relative_to(PKG)} imports {name}"
        for f in files
        for name in sorted(_imports(f, runtime_only=layer in _RUNTIME_ONLY))
        if any(name == p or name.startswith(p + ".") for p in FORBIDDEN[layer])
    ]
    assert not bad, "\n".join(bad)


def test_only_clock_module_reads_the_clock() -> None:
    offenders = []
    for f in sorted(PKG.rglob("*.py")):
        if f.name == "clock.py":
            continue
        text = f.read_text()
        if "time.monotonic(" in text or "time.time(" in text or "time.perf_counter(" in text:
            offenders.append(str(f.relative_to(PKG)))
    assert not offenders, offenders


def test_only_cli_configures_structlog() -> None:
    offenders = [
        str(f.relative_to(PKG))
        for f in sorted(PKG.rglob("*.py"))
        if "structlog.configure(" in f.read_text() and "cli" not in f.relative_to(PKG).parts
    ]
    assert not offenders, offenders
