"""The package's shape: no import cycle between its modules, no module over 500 lines."""

import ast
import importlib
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAX_LINES = 500  # in ruff format's layout (a call that does not fit gets one argument a line)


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
                base = ".".join(
                    package.split(".")[: len(package.split(".")) - node.level + 1] + ([base] if base else [])
                )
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
            raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(n) :] + [n]))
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


def test_no_module_is_over_the_line_limit():
    long = {
        str(p.relative_to(ROOT)): n
        for p in _modules().values()
        if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_LINES
    }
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
    research = {
        n
        for n in reached
        if n.startswith(
            ("jarfix.research.training", "jarfix.research.benchmark", "jarfix.research.baselines.smoothnet")
        )
    }
    assert not research, f"the command reaches research code: {sorted(research)}"


# the top level holds the algorithm's core only: running many files is in jarfix/batch/, research code in
# jarfix/research/, helpers on trajectories in jarfix/numerics/, the command in jarfix/cli/
MAX_TOP_LEVEL_MODULES = 9


def test_the_top_level_of_the_package_is_small():
    top = sorted(p.stem for p in (ROOT / "jarfix").glob("*.py") if p.stem not in ("__init__", "__main__"))
    assert len(top) <= MAX_TOP_LEVEL_MODULES, top


def test_the_command_imports_no_research_code_at_all():
    modules = _modules()
    graph = {name: _imports(path, name, modules) for name, path in modules.items()}
    reached, todo = set(), ["jarfix.cli", "jarfix.api"]
    while todo:
        n = todo.pop()
        if n not in reached:
            reached.add(n)
            todo.extend(graph[n])
    assert not {n for n in reached if n.startswith("jarfix.research")}


DOTTED = re.compile(r"\bjarfix(?:\.[A-Za-z_][A-Za-z_0-9]*)+")


def _docs_names() -> set[tuple[str, str]]:
    """Every ``jarfix.…`` name the README and docs/ mention, with the page."""
    found = set()
    for page in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), ROOT / "scripts" / "README.md"]:
        text = page.read_text(encoding="utf-8")
        found.update((page.name, m.group(0).rstrip(".")) for m in DOTTED.finditer(text))
        for m in re.finditer(r"from (jarfix[\w.]*) import ([\w, ]+)", text):
            found.update((page.name, f"{m.group(1)}.{n.strip()}") for n in m.group(2).split(",") if n.strip())
    return found


def _resolves(name: str) -> bool:
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        try:
            for attribute in parts[i:]:
                obj = getattr(obj, attribute)
        except AttributeError:
            return False
        return True
    return False


def test_every_name_the_docs_mention_exists():
    names = _docs_names()
    assert len(names) > 20  # the pages were read
    missing = sorted(f"{page}: {name}" for page, name in names if not _resolves(name))
    assert not missing, missing
