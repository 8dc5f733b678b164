"""Import direction and source hygiene, read from the source with ``ast`` (nothing is imported).

- No cycle among the package's imports: neither among the module-level imports (those that
  run when a module is loaded) nor among all of them, imports inside functions (and under
  ``TYPE_CHECKING``) included: a function's import that closes a circle (``registry``'s
  look-up importing the components that import ``registry``) does not break a load, but it
  ties the modules into one knot all the same.
- Only the table of built-ins (``auvjax/builtins.py``) registers components when it is
  loaded: no component registers itself.
- The library never imports the command line: only ``auvjax/cli.py`` and ``auvjax/commands/``
  may import ``auvjax.cli`` or ``auvjax.commands``, at module level or in a function.
- Every ``# fmt: skip`` says why, on its line (``# fmt: skip (aligned table)``) or in a comment
  on the line before.
"""

from __future__ import annotations

import ast
import io
import itertools
import re
import tokenize
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "auvjax"
CLI = ("auvjax.cli", "auvjax.commands")


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _is_package(name: str) -> bool:
    return MODULES[name].name == "__init__.py"


def _resolve(module: str, node: ast.ImportFrom) -> str:
    """The absolute module a ``from ... import`` names (before its imported names)."""
    if not node.level:
        return node.module or ""
    base = module.split(".") if _is_package(module) else module.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _targets(module: str, node: ast.Import | ast.ImportFrom) -> list[str]:
    """The package modules an import statement loads (a submodule named in ``from X import Y`` counts)."""
    if isinstance(node, ast.Import):
        names = [alias.name for alias in node.names]
    else:
        base = _resolve(module, node)
        names = [f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base for a in node.names]
    return sorted({n for n in names if n == "auvjax" or n.startswith("auvjax.")})


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(module: str) -> tuple[dict[str, int], dict[str, int]]:
    """``(module_level, in_functions)``: imported package module -> first line."""
    tree = ast.parse(MODULES[module].read_text(encoding="utf-8"))
    top: dict[str, int] = {}
    late: dict[str, int] = {}

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                for target in _targets(module, child):
                    (late if in_function else top).setdefault(target, child.lineno)
            elif isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                visit(child, True)
            elif isinstance(child, ast.If) and _is_type_checking(child):
                visit(child, True)  # not run at import time
            else:
                visit(child, in_function)

    visit(tree, False)
    return top, late


GRAPH = {m: _imports(m) for m in MODULES}


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (or a self-import), each as a
    cycle through them (Tarjan's algorithm, then a shortest path back to the start)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def strongconnect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                strongconnect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in edges.get(v, ()):
                found.append(_cycle_through(sorted(comp), edges))

    for v in sorted(edges):
        if v not in index:
            strongconnect(v)
    return found


def _cycle_through(comp: list[str], edges: dict[str, set[str]]) -> list[str]:
    start, members = comp[0], set(comp)
    paths = {start: [start]}
    queue = [start]
    while queue:
        v = queue.pop(0)
        for w in sorted(edges.get(v, ())):
            if w == start:
                return paths[v] + [start]
            if w in members and w not in paths:
                paths[w] = paths[v] + [w]
                queue.append(w)
    return comp


def _describe(cycle: list[str], level: int) -> str:
    hops = [f"{a} -> {b} (line {GRAPH[a][level][b]})" for a, b in itertools.pairwise(cycle)]
    return "; ".join(hops)


def test_graph_sees_the_package() -> None:
    # The test must be able to fail: it finds the modules and their imports.
    assert "auvjax.study.runner" in MODULES and "auvjax.cli" in MODULES
    top, late = GRAPH["auvjax.study.runner"]
    assert "auvjax.study.config" in top and "auvjax.study.report" in late
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c", "a"]]


def test_no_import_cycle_at_module_level() -> None:
    edges = {m: set(top) for m, (top, _) in GRAPH.items()}
    cycles = _cycles(edges)
    assert not cycles, "module-level import cycles:\n" + "\n".join(_describe(c, 0) for c in cycles)


def test_no_import_cycle_at_all() -> None:
    """Imports in functions count: the module-dependency graph has no circle at all."""
    edges = {m: set(top) | set(late) for m, (top, late) in GRAPH.items()}
    lines = [
        " ; ".join(
            f"{a} -> {b} (line {GRAPH[a][0].get(b) or GRAPH[a][1][b]}{'' if b in GRAPH[a][0] else ', in a function'})"
            for a, b in itertools.pairwise(c)
        )
        for c in _cycles(edges)
    ]
    assert not lines, "import cycles (imports in functions included):\n" + "\n".join(lines)


def test_a_cycle_through_a_function_import_is_found() -> None:
    # registry's look-up importing a component that imports registry at module level
    top = {"registry": set(), "component": {"registry"}, "table": {"component", "registry"}}
    late = {"registry": {"component"}}
    assert _cycles(top) == []
    both = {m: top[m] | late.get(m, set()) for m in top}
    assert _cycles(both) == [["component", "registry", "component"]]


def _registers_at_import(module: str) -> list[int]:
    """Lines of module-level statements that call a ``register_*`` function."""
    tree = ast.parse(MODULES[module].read_text(encoding="utf-8"))
    lines = []
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            continue
        for call in ast.walk(node):
            if isinstance(call, ast.Call):
                func = call.func
                name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
                if name.startswith("register_") and not name.startswith("register_pytree"):
                    lines.append(call.lineno)
    return lines


def test_only_the_builtin_table_registers() -> None:
    assert _registers_at_import("auvjax.builtins")  # the check sees the table's registrations
    bad = [
        f"{MODULES[m].relative_to(ROOT)}:{line}"
        for m in MODULES
        if m != "auvjax.builtins"
        for line in _registers_at_import(m)
    ]
    assert not bad, "components register themselves (list them in auvjax/builtins.py):\n" + "\n".join(bad)


def _is_cli(module: str) -> bool:
    return any(module == c or module.startswith(c + ".") for c in CLI)


def test_library_never_imports_the_command_line() -> None:
    bad = [
        f"{MODULES[m].relative_to(ROOT)}:{line} imports {target}"
        for m, (top, late) in GRAPH.items()
        if not _is_cli(m)
        for target, line in sorted({**late, **top}.items())
        if _is_cli(target)
    ]
    assert not bad, "\n".join(bad)


SKIP = re.compile(r"#\s*fmt:\s*skip\b(.*)$")


def _unexplained_skips(text: str) -> list[int]:
    """Lines with a ``# fmt: skip`` comment that gives no reason, on its line or in a comment
    on the line before the statement it ends."""
    lines = text.splitlines()
    bad = []
    start = None  # first line of the current logical line
    for tok in tokenize.generate_tokens(io.StringIO(text).readline):
        if tok.type in (tokenize.NEWLINE, tokenize.NL) and tok.line.strip() == "" or tok.type == tokenize.NEWLINE:
            start = None
            continue
        if start is None and tok.type not in (tokenize.NL, tokenize.INDENT, tokenize.DEDENT, tokenize.COMMENT):
            start = tok.start[0]
        if tok.type != tokenize.COMMENT or not (m := SKIP.search(tok.string)):
            continue
        if m.group(1).strip(" :;,-—()"):
            continue
        first = start or tok.start[0]
        above = lines[first - 2].strip() if first >= 2 else ""
        if not (above.startswith("#") and not SKIP.search(above)):
            bad.append(tok.start[0])
    return bad


def _python_files() -> list[Path]:
    skip = {".venv", ".git", "node_modules", "build", "dist", ".ruff_cache", ".pytest_cache"}
    return sorted(p for p in ROOT.rglob("*.py") if not skip & set(p.relative_to(ROOT).parts))


@pytest.mark.parametrize(
    ("source", "ok"),
    [
        ("x = 1  # fmt: skip\n", False),
        ("x = 1  # fmt: skip (aligned table)\n", True),
        ("x = 1  # fmt: skip: aligned table\n", True),
        ("# the table below is aligned by hand\nx = 1  # fmt: skip\n", True),
        ("# aligned by hand\nx = {1: 2,\n     3: 4}  # fmt: skip\n", True),
        ("x = {1: 2,\n     3: 4}  # fmt: skip\n", False),
        ("y = 2  # fmt: skip (why)\nx = 1  # fmt: skip\n", False),
        ('s = "# fmt: skip"\n', True),
    ],
)
def test_fmt_skip_rule(source: str, ok: bool) -> None:
    assert (not _unexplained_skips(source)) == ok


def test_every_fmt_skip_says_why() -> None:
    bad = [
        f"{p.relative_to(ROOT)}:{row}"
        for p in _python_files()
        for row in _unexplained_skips(p.read_text(encoding="utf-8"))
    ]
    assert not bad, "`# fmt: skip` without a reason (write `# fmt: skip (why)`, or a comment above):\n" + "\n".join(bad)


def test_no_function_shadows_its_module() -> None:
    """``auvjax.X`` is the module ``auvjax/X.py`` for every module of the package (no re-exported
    function of the same name hides it, as ``auvjax.rollout`` and ``auvjax.simulate`` once did)."""
    import importlib
    import types

    import auvjax

    for path in sorted(Path(auvjax.__file__).parent.glob("*.py")):
        name = path.stem
        if name == "__init__":
            continue
        importlib.import_module(f"auvjax.{name}")
        assert isinstance(getattr(auvjax, name), types.ModuleType), f"auvjax.{name} is not the module {path.name}"
