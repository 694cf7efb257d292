"""The package's import graph has no cycle.

Every ``import`` of a ``shapeverse_warp`` module counts, at module level or inside a function (a deferred
import still ties the two modules: one cannot be understood, moved or tested without the other). The graph is
read from the source with ``ast``, so nothing is imported; ``kernels/`` is read as ``shapeverse_warp.kernels``,
as it is installed.

Importing ``a.b.c`` first runs the ``__init__`` of ``a`` and of ``a.b``, so an import counts as an edge to every
package above its target too (``import shapeverse_warp.rl.pretrained`` runs ``rl/__init__``, which imports the
runner): a cycle through a package ``__init__`` is a cycle.
"""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {"shapeverse_warp": ROOT / "shapeverse_warp", "shapeverse_warp.kernels": ROOT / "kernels"}


def _modules() -> dict[str, Path]:
    out = {}
    for prefix, folder in PACKAGES.items():
        for path in folder.rglob("*.py"):
            parts = list(path.relative_to(folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join([prefix, *parts])] = path
    return out


def _resolve(name: str, modules: dict) -> str | None:
    """The module that ``name`` (a module or a name inside one) belongs to."""
    while name and name not in modules:
        name = name.rpartition(".")[0]
    return name or None


def import_graph() -> dict[str, set[str]]:
    """module -> the package modules it imports (``from a import b`` counts ``a.b`` when that is a module)."""
    modules = _modules()
    graph = {}
    for module, path in modules.items():
        edges = set()
        package = module if path.name == "__init__.py" else module.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
            targets = []
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(anchor + ([base] if base else []))
                targets = [f"{base}.{alias.name}" for alias in node.names] + [base]
            for target in targets:
                hit = _resolve(target, modules)
                while hit:
                    if hit != module and not module.startswith(hit + "."):
                        edges.add(hit)
                    hit = hit.rpartition(".")[0]
        graph[module] = edges
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of the graph as a list of modules (first == last), or None."""
    state = {}
    stack = []

    def visit(node):
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def test_the_checker_finds_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_the_graph_is_read():
    graph = import_graph()
    assert "shapeverse_warp.sim.world" in graph["shapeverse_warp.env.imitation_env"]
    assert "shapeverse_warp.kernels.pd" in graph["shapeverse_warp.sim.world"]


def test_a_package_init_counts():
    """``from a.b import c`` runs ``a/b/__init__``: the edge to the package is in the graph (a cycle that only
    closes through a package ``__init__`` is found); a module's own packages are not its edges."""
    graph = import_graph()
    assert "shapeverse_warp.rl" in graph["shapeverse_warp.training"]
    assert "shapeverse_warp.rl" not in graph["shapeverse_warp.rl.runner"]
    assert "shapeverse_warp" not in graph["shapeverse_warp.training"]


def test_validation_depends_on_nothing_in_rl():
    """Checking a configuration (``train.init=pretrained:<name>`` included) loads neither torch nor the runner:
    the names of the shipped policies are read through :mod:`shapeverse_warp.policy_index`."""
    upward = sorted(t for t in graph_closure("shapeverse_warp.validation") if t.startswith("shapeverse_warp.rl"))
    assert not upward, f"validation reaches {upward}"


def graph_closure(module: str) -> set[str]:
    """Every package module that importing ``module`` may run (deferred imports included)."""
    graph, seen, todo = import_graph(), set(), [module]
    while todo:
        for nxt in graph.get(todo.pop(), ()):
            if nxt not in seen:
                seen.add(nxt)
                todo.append(nxt)
    return seen


def test_no_import_cycle():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_body_does_not_import_the_output_layer():
    """body/ sits below io/ (io writes bodies' rollouts); it writes its files with shapeverse_warp.atomic."""
    graph = import_graph()
    upward = sorted((module, target) for module, targets in graph.items() if module.startswith("shapeverse_warp.body")
                    for target in targets if target == "shapeverse_warp.io" or target.startswith("shapeverse_warp.io."))
    assert not upward, f"body imports io: {upward}"


def test_checking_a_shipped_policy_name_loads_neither_torch_nor_rl():
    """The same, run: ``train.init=pretrained:<name>`` and ``checkpoint=pretrained`` are checked with the index
    alone."""
    import subprocess
    import sys

    code = ("import sys\n"
            "from shapeverse_warp import validation\n"
            "validation.check_field('train', 'init', 'pretrained')\n"
            "validation.TOP_LEVEL['checkpoint']('checkpoint', 'pretrained')\n"
            "print(sorted(m for m in sys.modules if m == 'torch' or m.startswith('shapeverse_warp.rl')))\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


REPORT_ROOMS = ("report", "report_text", "comparison", "body_analysis")
"""The report's modules (writing, text, verdicts on the bodies, the analysis of each body)."""


def test_report_rooms_stay_small_and_text_judges_nothing():
    """The report is in rooms of at most 600 lines each; its text reads the verdicts, never computes them
    (report_text imports neither comparison nor the writer), and the analysis of the bodies sits below both."""
    folder = PACKAGES["shapeverse_warp"] / "analysis"
    sizes = {name: len((folder / f"{name}.py").read_text(encoding="utf-8").splitlines()) for name in REPORT_ROOMS}
    assert max(sizes.values()) <= 600, sizes
    graph = import_graph()
    room = {name: f"shapeverse_warp.analysis.{name}" for name in REPORT_ROOMS}
    assert not graph[room["report_text"]] & {room["comparison"], room["report"]}
    assert not graph[room["body_analysis"]] & {room["comparison"], room["report"], room["report_text"]}


def test_the_viewer_sits_on_top_and_io_keeps_readers_and_writers():
    """The browser viewer is its own room above io/ and analysis/: io/ (readers and writers) imports nothing
    of it, and nothing in the package does (the command line loads ``viewer.cli`` by name)."""
    graph = import_graph()
    viewer = "shapeverse_warp.viewer"
    users = sorted(module for module, targets in graph.items() if not module.startswith(viewer)
                   and any(t == viewer or t.startswith(viewer + ".") for t in targets))
    assert not users, f"{users} import the viewer"
    assert not [m for m in graph if m.startswith("shapeverse_warp.io.") and "viewer" in m.rpartition(".")[2]]


def test_body_imports_nothing_from_sim():
    """body/ sits below sim/: the collision pair sets and the rest-overlap pairs are in body/collision, which
    sim/world and body/tissue read."""
    graph = import_graph()
    sim = "shapeverse_warp.sim"
    upward = sorted((module, target) for module, targets in graph.items() if module.startswith("shapeverse_warp.body")
                    for target in targets if target == sim or target.startswith(sim + "."))
    assert not upward, f"body imports sim: {upward}"


MAX_MODULE_LINES = 800


def test_no_package_module_over_800_lines():
    """A module past 800 lines is split into rooms by job (motion/contact_*, motion/bvh_*, analysis/foot_contact)."""
    sizes = {module: len(path.read_text(encoding="utf-8").splitlines()) for module, path in _modules().items()}
    large = {module: n for module, n in sizes.items() if n > MAX_MODULE_LINES}
    assert not large, large
