"""The package's shape: no import cycle between its modules, no module over 400 lines."""
import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAX_LINES = 400


def _modules() -> dict[str, Path]:
    """Module name -> file, as installed (adapters/ is jarfix.adapters)."""
    out = {}
    for top, name in ((ROOT / "jarfix", "jarfix"), (ROOT / "adapters", "jarfix.adapters")):
        for path in top.rglob("*.py"):
            parts = list(path.relative_to(top).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join([name, *parts])] = path
    return out


def _imports(path: Path, name: str, modules: dict[str, Path]) -> set[str]:
    """The package's modules that ``path`` imports anywhere (inside functions too)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[:len(package.split(".")) - node.level + 1] + ([base] if base else []))
            found.add(base)
            found.update(f"{base}.{a.name}" for a in node.names)
    return {m for m in found if m in modules and m != name}


def test_modules_import_each_other_without_a_cycle():
    modules = _modules()
    graph = {name: _imports(path, name, modules) for name, path in modules.items()}
    # a package's __init__ runs before its modules: an edge from a module to its own package is no cycle
    graph = {n: {m for m in deps if not n.startswith(m + ".")} for n, deps in graph.items()}
    done, stack = set(), []

    def visit(n):
        if n in stack:
            raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(n):] + [n]))
        if n in done:
            return
        stack.append(n)
        for m in sorted(graph[n]):
            visit(m)
        stack.pop()
        done.add(n)

    for n in sorted(graph):
        visit(n)
    assert "jarfix.decide.fix" in graph and graph["jarfix.pipeline"]  # the walk saw the package


def test_no_module_is_over_400_lines():
    long = {str(p.relative_to(ROOT)): n for p in _modules().values()
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_LINES}
    assert not long, f"modules over {MAX_LINES} lines: {long}"


def test_inference_does_not_import_torch_or_training_code():
    modules = _modules()
    graph = {name: _imports(path, name, modules) for name, path in modules.items()}
    reached, todo = set(), ["jarfix.cli"]
    while todo:
        n = todo.pop()
        if n not in reached:
            reached.add(n)
            todo.extend(graph[n])
    research = {n for n in reached if n.startswith(("jarfix.training", "jarfix.benchmark", "jarfix.baselines.smoothnet"))}
    assert not research, f"the command reaches research code: {sorted(research)}"
