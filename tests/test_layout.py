"""The package layout: no import circles in cosim/, the campaign as a package, README's layout complete."""

from __future__ import annotations

import ast
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "cosim"


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports(tree: ast.AST) -> list[ast.Import | ast.ImportFrom]:
    """Every import statement, also inside functions (a lazy import back is still a circle), except
    those under ``if TYPE_CHECKING:`` (never executed)."""
    found: list[ast.Import | ast.ImportFrom] = []

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            found.append(node)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return found


def import_graph(pkg: Path = PKG) -> dict[str, set[str]]:
    """Intra-package imports: module -> the modules of the package it imports.  ``from . import x``
    is an edge to the submodule ``x`` if there is one (the package is imported already), else to the
    package; ``from .a import b`` likewise to ``a.b`` or ``a``."""
    files = {_module_name(p, pkg.parent): p for p in pkg.rglob("*.py")}
    modules = set(files)
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for mod, path in files.items():
        is_pkg = path.name == "__init__.py"
        here = mod.split(".") if is_pkg else mod.split(".")[:-1]
        for node in _imports(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                base = here[:len(here) - node.level + 1] if node.level else []
                if node.level and len(base) < 1:
                    continue
                target = ".".join(base + ([node.module] if node.module else []))
                subs = [f"{target}.{a.name}" for a in node.names if f"{target}.{a.name}" in modules]
                targets = subs + ([target] if len(subs) < len(node.names) else [])
            for t in targets:
                # the deepest module of the package the name refers to
                while t and t not in modules:
                    t = t.rpartition(".")[0]
                if t and t != mod:
                    graph[mod].add(t)
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle (a list of modules, first == last), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def dfs(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                return stack[stack.index(n):] + [n]
            if n not in state and (c := dfs(n)):
                return c
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (c := dfs(m)):
            return c
    return None


def test_the_import_graph_of_cosim_is_acyclic() -> None:
    graph = import_graph()
    assert len(graph) > 25 and "cosim.campaign.runner" in graph
    # the graph is real: the edges the checker must see are there
    assert "cosim.campaign.spec" in graph["cosim.campaign.case"]
    assert "cosim.campaign.cli" in graph["cosim.cli"]
    assert find_cycle(graph) is None, " -> ".join(find_cycle(graph) or [])


def test_the_cycle_finder_finds_a_lazy_import_back(tmp_path: Path) -> None:
    # what the campaign was before it became a package: a module registering its CLI with a lazy
    # import of a module that imports it back; an import under TYPE_CHECKING is no edge
    pkg = tmp_path / "cosim"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "campaign.py").write_text("def _register():\n    from . import campaign_cli\n")
    (pkg / "campaign_cli.py").write_text("from .campaign import X\n")
    (pkg / "hints.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                                  "    from .campaign import X\n")
    graph = {k.rpartition(".")[2]: {t.rpartition(".")[2] for t in v} for k, v in import_graph(pkg).items()}
    assert graph["campaign"] == {"campaign_cli"} and graph["campaign_cli"] == {"campaign"}
    assert graph["hints"] == set()
    cycle = find_cycle(import_graph(pkg))
    assert cycle is not None and {c.rpartition(".")[2] for c in cycle} == {"campaign", "campaign_cli"}
    (pkg / "campaign.py").write_text("X = 1\n")
    assert find_cycle(import_graph(pkg)) is None


@pytest.mark.parametrize("name", ["SHIPPED_CAMPAIGN", "load_campaign", "draw_run", "run_campaign",
                                  "CampaignAbort", "RunTask", "run_one", "summarize"])
def test_the_campaign_names_users_import_are_in_the_package(name: str) -> None:
    import cosim.campaign
    assert hasattr(cosim.campaign, name)


def test_the_readme_layout_lists_every_top_level_folder_and_cosim_part() -> None:
    git = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True)
    if git.returncode != 0:
        pytest.skip("not a git checkout")
    folders = {f.split("/")[0] for f in git.stdout.splitlines() if "/" in f}
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    start = readme.index("## Layout")
    end = readme.find("\n## ", start + 3)
    section = readme[start:end if end > 0 else None]
    for name in sorted(folders) + ["cosim/campaign", "cosim/fastloop"]:
        assert f"{name}/" in section, f"README's layout section does not list {name}/"
