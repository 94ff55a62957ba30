"""The house in order: who may import whom, no import cycles, a deployable companion.

* the companion (``companion``) imports nothing of the simulator or the harness,
  so ``python -m companion run`` on a vehicle's computer needs neither;
* the software vehicle (``sim_vehicle``) uses only the companion's shared protocol
  layer (dialect, geometry, parameter tables, observations, MAVLink helpers), never
  its executive, strategies, process or command line;
* only the harness joins the two;
* no import cycle anywhere (module-level imports, as Python runs them).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("companion", "sim_vehicle", "harness")
#: what the software vehicle may import of the companion: the protocol both sides speak
SHARED = ("companion.config", "companion.params", "companion.mission", "companion.geometry",
          "companion.cli_args", "companion.observations", "companion.dialect",
          "companion.link.signing", "companion.link.cache", "companion.link.statustext",
          "companion.link.transport",
          # the per-scan kernels: the lattice view (geometry) and the simulated sonar's arithmetic
          "companion.kernels")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")}


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """Project modules imported at module level by ``name`` (not inside functions)."""
    tree = ast.parse(path.read_text(), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in tree.body:
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*up, base] if base else up)
            targets = [base] + [f"{base}.{a.name}" for a in node.names]
        else:
            continue
        for t in targets:
            while t and t not in known:
                t = t.rpartition(".")[0]
            if t and t != name:
                found.add(t)
    return found


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    return {n: _imports(n, p, set(mods)) for n, p in mods.items()}


def _under(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def test_no_import_cycles():
    graph = _graph()
    state: dict[str, int] = {}
    cycles: list[list[str]] = []

    def visit(n: str, stack: list[str]) -> None:
        state[n] = 1
        for m in sorted(graph[n]):
            if state.get(m) == 1:
                cycles.append(stack[stack.index(m):] + [m])
            elif m not in state:
                visit(m, [*stack, m])
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n, [n])
    # a package's __init__ re-exporting its own modules is not a cycle of ideas, but Python
    # still runs it as one: none are allowed
    assert not cycles, cycles


def test_the_companion_imports_neither_simulator_nor_harness():
    graph = _graph()
    bad = {n: sorted(m for m in deps if not _under(m, "companion"))
           for n, deps in graph.items() if _under(n, "companion")}
    assert not {n: d for n, d in bad.items() if d}


def test_the_vehicle_uses_only_the_shared_protocol_layer_of_the_companion():
    graph = _graph()
    bad = {n: sorted(m for m in deps if _under(m, "companion")
                     and not any(_under(m, s) for s in SHARED))
           for n, deps in graph.items() if _under(n, "sim_vehicle")}
    assert not {n: d for n, d in bad.items() if d}
    assert not any(_under(m, "harness") for n, deps in graph.items() if _under(n, "sim_vehicle")
                   for m in deps)


def test_companion_run_help_loads_no_simulator_module():
    p = subprocess.run([sys.executable, "-X", "importtime", "-m", "companion", "run", "--help"],
                       capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert p.returncode == 0 and "usage" in p.stdout
    loaded = [ln.rsplit("|", 1)[-1].strip() for ln in p.stderr.splitlines() if "|" in ln]
    assert "companion.run_command" in loaded  # the trace is real
    assert not [m for m in loaded if m.split(".")[0] in ("sim_vehicle", "harness")]
