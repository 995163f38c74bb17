"""The shape of the Python package, read from its source with `ast` (nothing is imported): the
layers of DEVELOPERS.md (no import up them), no import cycle (imports inside functions
included), no library module that imports the CLI or the commands, no module over 700 lines,
no function over 120 lines."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "python" / "eurocalib"
MAX_MODULE_LINES = 700
MAX_FUNCTION_LINES = 120
COMMAND_LAYER = ("eurocalib.cli", "eurocalib.commands")
# The floors of DEVELOPERS.md, bottom first: a module may import its own floor and those below.
# A top-level name not listed sits on the top floor (cli, commands).
FLOORS = [
    ("_core", "errors", "_version", "util", "geometry"),
    ("", "io"),  # "": the package's own __init__ (open_dataset)
    ("report",),
    ("detection", "cameras", "camera_imu", "groundtruth", "gt_tables", "imu_noise", "compare", "synthetic", "_solver"),
    ("cross_validation", "verify"),  # solve with the task modules (blocks; a calibration held)
    ("registry",),
    ("batch",),
]


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules(root: Path) -> dict:
    """name -> (path, is_package, ast tree) of every .py file under root."""
    out = {}
    for path in sorted(root.rglob("*.py")):
        out[module_name(path, root)] = (path, path.name == "__init__.py", ast.parse(path.read_text(), str(path)))
    for path in sorted(root.rglob("*.so")):  # compiled extensions (_core): leaves of the graph
        out[module_name(path.with_name(path.name.split(".")[0] + ".py"), root)] = (path, False, ast.Module([], []))
    return out


def _resolve(name: str, known: dict) -> str | None:
    """The longest known module that `name` is or lies in (an imported function resolves to its
    module)."""
    while name and name not in known:
        name = name.rpartition(".")[0]
    return name or None


def import_graph(mods: dict) -> dict:
    """module -> set of package modules it imports, at any depth of the file (function bodies
    included), relative imports resolved. `from pkg import sub` counts as importing pkg.sub when
    sub is a module, else pkg."""
    graph = {}
    for name, (_path, is_pkg, tree) in mods.items():
        deps = set()
        package = name if is_pkg else name.rpartition(".")[0]
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")
                    base = base[: len(base) - (node.level - 1)]
                    origin = ".".join(base + ([node.module] if node.module else []))
                else:
                    origin = node.module or ""
                targets = [f"{origin}.{a.name}" if f"{origin}.{a.name}" in mods else origin for a in node.names]
            else:
                continue
            for t in targets:
                r = _resolve(t, mods)
                if r is not None and r != name:
                    deps.add(r)
        graph[name] = deps
    # Importing a.b.c runs a/__init__ and a/b/__init__: the parents are dependencies too.
    for name, deps in graph.items():
        for d in list(deps):
            parent = d.rpartition(".")[0]
            while parent:
                if parent != name and not name.startswith(parent + "."):
                    deps.add(parent)
                parent = parent.rpartition(".")[0]
    return graph


def find_cycle(graph: dict) -> list | None:
    """One import cycle as [a, b, ..., a], or None (iterative depth-first search)."""
    state = {}
    for start in sorted(graph):
        if start in state:
            continue
        stack = [(start, iter(sorted(graph[start])))]
        path = [start]
        state[start] = "open"
        while stack:
            node, it = stack[-1]
            nxt = next(it, None)
            if nxt is None:
                state[node] = "done"
                stack.pop()
                path.pop()
            elif state.get(nxt) == "open":
                return path[path.index(nxt):] + [nxt]
            elif nxt not in state:
                state[nxt] = "open"
                path.append(nxt)
                stack.append((nxt, iter(sorted(graph.get(nxt, ())))))
    return None


def floor(module: str) -> int:
    top = module.split(".")[1] if "." in module else ""
    return next((i for i, names in enumerate(FLOORS) if top in names), len(FLOORS))


def upward_imports(graph: dict) -> list:
    return [f"{m} (floor {floor(m)}) imports {d} (floor {floor(d)}): an import up the layers"
            for m, deps in sorted(graph.items()) for d in sorted(deps) if floor(d) > floor(m)]


def shape_problems(root: Path) -> list:
    mods = modules(root)
    graph = import_graph(mods)
    problems = []
    cycle = find_cycle(graph)
    if cycle:
        problems.append("import cycle: " + " -> ".join(cycle))
    for name, deps in sorted(graph.items()):
        if name.startswith(COMMAND_LAYER) and (name in COMMAND_LAYER or name.startswith("eurocalib.commands.")):
            continue
        for d in sorted(deps):
            if d == "eurocalib.cli" or d == "eurocalib.commands" or d.startswith("eurocalib.commands."):
                problems.append(f"{name} imports {d}: the library may not depend on the CLI")
    for _name, (path, _is_pkg, tree) in sorted(mods.items()):
        if path.suffix != ".py":
            continue
        n = len(path.read_text().splitlines())
        if n > MAX_MODULE_LINES:
            problems.append(f"{path.relative_to(root.parent)}: {n} lines (at most {MAX_MODULE_LINES})")
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1
                if length > MAX_FUNCTION_LINES:
                    problems.append(f"{path.relative_to(root.parent)}:{node.lineno}: {node.name} is {length} lines "
                                    f"(at most {MAX_FUNCTION_LINES})")
    return problems


def test_package_shape():
    problems = shape_problems(PACKAGE)
    assert not problems, "\n".join(problems)


def test_no_import_goes_up_the_layers():
    problems = upward_imports(import_graph(modules(PACKAGE)))
    assert not problems, "\n".join(problems)


def _write(root: Path, files: dict) -> Path:
    pkg = root / "eurocalib"
    for rel, text in files.items():
        (pkg / rel).parent.mkdir(parents=True, exist_ok=True)
        (pkg / rel).write_text(text)
    return pkg


@pytest.mark.parametrize("files, expected", [
    ({"__init__.py": "", "a.py": "def f():\n    from eurocalib import b\n", "b.py": "from . import a\n"},
     "import cycle: eurocalib.a -> eurocalib.b -> eurocalib.a"),
    ({"__init__.py": "", "io/__init__.py": "", "io/x.py": "def f():\n    from ..tasks import g\n",
      "tasks.py": "from eurocalib.io.x import f\n"},
     "import cycle: eurocalib.io.x -> eurocalib.tasks -> eurocalib.io.x"),
    ({"__init__.py": "", "cli.py": "", "lib.py": "def f():\n    import eurocalib.cli\n"},
     "eurocalib.lib imports eurocalib.cli"),
    ({"__init__.py": "", "commands/__init__.py": "", "commands/x.py": "", "lib.py": "from .commands import x\n"},
     "eurocalib.lib imports eurocalib.commands.x"),
    ({"__init__.py": "", "big.py": "x = 1\n" * 701}, "big.py: 701 lines"),
    ({"__init__.py": "", "long.py": "def f():\n" + "    x = 1\n" * 120}, "long.py:1: f is 121 lines"),
])
def test_shape_check_fails_on_a_bad_package(tmp_path, files, expected):
    problems = shape_problems(_write(tmp_path, files))
    assert any(expected in p for p in problems), problems


def test_layer_check_fails_on_an_import_up(tmp_path):
    pkg = _write(tmp_path, {"__init__.py": "", "io/__init__.py": "", "io/x.py": "def f():\n    from eurocalib import report\n",
                            "report/__init__.py": ""})
    assert upward_imports(import_graph(modules(pkg))) == [
        "eurocalib.io.x (floor 1) imports eurocalib.report (floor 2): an import up the layers"]


def test_shape_check_passes_a_layered_package(tmp_path):
    pkg = _write(tmp_path, {"__init__.py": "", "io/__init__.py": "", "io/x.py": "import numpy\n",
                            "tasks.py": "from .io import x\n", "cli.py": "from eurocalib import tasks\n",
                            "commands/__init__.py": "", "commands/a.py": "from eurocalib import tasks, cli\n"})
    assert shape_problems(pkg) == []
