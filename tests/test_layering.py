"""The structure the architecture promises, checked on the source (docs/architecture.md).

* Only ``sim/`` knows how a simulator works: no module outside it imports a private name of a
  ``sim`` module, reaches into a simulator's or replay's private members, or branches on a
  simulator's class (``isinstance(sim, NativeSimulator)``); they use the one seam
  (``Simulator.evaluate(decisions, per_gait, robots)``, ``Replay(...)(decisions, robots)``).
* The command line draws nothing: no module of ``cli`` imports matplotlib (or ``pyplot``).
* No package file is over 600 lines.
* The package stands on the Ctrl-C guard of its start, never on its console script: no module of
  it imports ``edagait`` (which imports the command line, the top of the package: an import of
  it from below would run against the layering), and ``_edagait_guard`` imports the standard
  library only (it runs before anything heavy is imported).
"""

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "edagait_jax"
SIM_CLASSES = {"Simulator", "MjxSimulator", "NativeSimulator", "SegmentedMjxSimulator",
               "NativeRollout", "Replay"}
SIM_OWNERS = ("sim", "simulator", "replay", "rollout", "native")


def _modules(exclude: str | None = None):
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(PKG)
        if exclude and rel.parts[0] == exclude:
            continue
        yield rel, ast.parse(path.read_text(), str(path))


def _name_of(node) -> str:
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        return node.attr
    return ""


def test_nothing_outside_sim_touches_a_simulators_private_parts():
    bad = []
    for rel, tree in _modules(exclude="sim"):
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith(
                    "edagait_jax.sim"):
                bad += [f"{rel}:{node.lineno} imports {a.name}" for a in node.names
                        if a.name.startswith("_")]
            elif (isinstance(node, ast.Attribute) and node.attr.startswith("_")
                  and not node.attr.startswith("__")
                  and any(o in _name_of(node.value).lower() for o in SIM_OWNERS)):
                bad.append(f"{rel}:{node.lineno} reaches {_name_of(node.value)}.{node.attr}")
            elif (isinstance(node, ast.Call) and _name_of(node.func) == "isinstance"
                  and len(node.args) == 2):
                kinds = node.args[1].elts if isinstance(node.args[1], ast.Tuple) else [
                    node.args[1]]
                hit = SIM_CLASSES & {_name_of(k) for k in kinds}
                if hit:
                    bad.append(f"{rel}:{node.lineno} branches on {sorted(hit)}")
    assert not bad, "\n".join(bad)


def test_the_command_line_imports_no_matplotlib():
    cli = [(rel, tree) for rel, tree in _modules() if rel.parts[0] in ("cli", "cli.py")]
    assert cli
    for rel, tree in cli:
        for node in ast.walk(tree):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or "", *(a.name for a in node.names)]
                     if isinstance(node, ast.ImportFrom) else [])
            assert not any(n.split(".")[0] == "matplotlib" or n == "pyplot" for n in names), (
                rel, node.lineno)


def test_no_package_file_is_over_600_lines():
    long = {str(p.relative_to(PKG)): n for p in PKG.rglob("*.py")
            if (n := len(p.read_text().splitlines())) > 600}
    assert not long, long


def _imported(tree) -> set[str]:
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            out.add((node.module or "").split(".")[0])
    return out


def test_the_package_imports_its_start_guard_not_its_console_script():
    users = [str(rel) for rel, tree in _modules() if "edagait" in _imported(tree)]
    assert not users, users
    guard = _imported(ast.parse((ROOT / "_edagait_guard.py").read_text()))
    assert guard and guard <= set(sys.stdlib_module_names) | {"__future__"}, guard
    entry = _imported(ast.parse((ROOT / "edagait.py").read_text()))
    assert "_edagait_guard" in entry and "edagait_jax" in entry, entry
