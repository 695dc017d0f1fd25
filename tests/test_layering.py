"""The import layering of DESIGN.md is one-way: tools -> jobs -> runtime -> recording /
experiments -> sim, drivers, control -> protocol. Library code never imports the CLI
package. Every import statement of every module (also the ones inside functions) is read
with ast, so a lazy import cannot hide a reversed edge."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# higher imports lower; the same rank only along the edges named in SAME_RANK
RANK = {
    "tools": 6,
    "jobs": 5,
    "runtime": 4,
    "recording": 3, "experiments": 3,
    "sim": 2, "drivers": 2, "control": 2,
    "safety": 1, "estimation": 1, "adaptation": 1,
    # the shared base: the protocol, then the project-wide modules
    "firmware_protocol": 0, "argtypes": -1, "config": -2, "outputs": -2, "errors": -3, "_numba_cache": -3,
}
SAME_RANK = {("sim", "drivers"), ("recording", "experiments")}   # one way each


def _unit(path: Path) -> str:
    rel = path.relative_to(ROOT).parts
    if rel[0] in ("tools", "firmware_protocol"):
        return rel[0]
    return rel[1] if len(rel) > 2 else rel[1].removesuffix(".py")   # hil/<pkg>/... or hil/<module>.py


def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
            [node.module] if isinstance(node, ast.ImportFrom) and node.module and node.level == 0 else [])
        for name in names:
            top = name.split(".")
            if top[0] in ("tools", "firmware_protocol"):
                out.add(top[0])
            elif top[0] == "hil" and len(top) > 1:
                out.add(top[1])
    return out


def _edges() -> set[tuple[str, str, str]]:
    files = [p for d in ("hil", "tools", "firmware_protocol") for p in (ROOT / d).rglob("*.py")]
    assert len(files) > 50, len(files)
    return {(_unit(p), dep, str(p.relative_to(ROOT))) for p in files for dep in _imports(p) if dep != _unit(p)}


def test_every_unit_has_a_rank():
    units = {u for u, _, _ in _edges()} | {d for _, d, _ in _edges()}
    assert units <= set(RANK), sorted(units - set(RANK))


def test_imports_go_down_the_layers_only():
    bad = [(f, u, d) for u, d, f in _edges()
           if RANK[d] > RANK[u] or (RANK[d] == RANK[u] and (u, d) not in SAME_RANK)]
    assert not bad, bad


def test_library_code_never_imports_the_cli_package():
    assert not [f for u, d, f in _edges() if d == "tools" and u != "tools"]
