"""The import graph of lcprep and lctrain, read from the source (AST), imports inside functions
and ``importlib.import_module("...")`` calls included: no cycles, and lctrain reaches lcprep only
through its public surface (docs/design.md, ../shared/DESIGN.md: "lctrain uses lcprep's format,
never its build")."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("lcprep", "lctrain")

# The faces of lcprep that lctrain may import from (docs/design.md names each, with what lctrain
# takes from it): the kernel modules at lcprep's root, and the package faces (``__init__``), never a
# module inside a package and never a private name.
LCPREP_FACES = (
    "lcprep",  # __version__
    "lcprep.errors",
    "lcprep.config",
    "lcprep.clikit",
    "lcprep.logs",
    "lcprep.format",  # the dataset format: sample codec, safe tar reader, manifest, dataset
    "lcprep.io",  # the one atomic-write helper
    "lcprep.prevention",  # predict: the reader
    "lcprep.pipeline",  # predict: the sweep (cut and extract a drive's windows for a recipe)
    "lcprep.engine",  # predict: the engines it maps drives with
    "lcprep.mcap",  # predict: a drive's MCAP export, which its predictions file extends
)


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def imports_of(name: str, path: Path, known: set[str]) -> set[str]:
    """Modules of ours that ``name`` imports anywhere in its file (top level and inside functions)."""
    tree = ast.parse(path.read_text(), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()

    def add(target: str) -> None:
        # `from a.b import c`: c may be a module (a.b.c) or a name in a.b
        while target and target not in known:
            target = target.rpartition(".")[0]
        if target and target != name:
            found.add(target)
        # Importing a.b.c runs a/__init__ and a/b/__init__ first: edges to those packages too,
        # unless the importer sits inside them (then they are already being imported).
        parent = target.rpartition(".")[0]
        while parent and parent.count(".") >= 1:
            if parent in known and not (name + ".").startswith(parent + "."):
                found.add(parent)
            parent = parent.rpartition(".")[0]

    # Imports under `if TYPE_CHECKING:` never run: they are annotations, not edges.
    skipped = {
        id(n)
        for node in ast.walk(tree)
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING"
        for n in ast.walk(node)
    }
    for node in ast.walk(tree):
        if id(node) in skipped:
            continue
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(up + ([base] if base else []))
            for alias in node.names:
                add(f"{base}.{alias.name}" if f"{base}.{alias.name}" in known else base)
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr == "import_module"
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            add(node.args[0].value)
    return found


def graph() -> dict[str, set[str]]:
    mods = modules()
    known = set(mods)
    return {name: imports_of(name, path, known) for name, path in mods.items()}


def cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(g.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            visit(v)
    return out


def test_the_graph_is_read_from_the_sources():
    g = graph()
    # known edges, one of each kind: top level, inside a function, importlib
    assert "lcprep.format.sample" in g["lcprep.pipeline.units"]
    assert "lcprep.datasets.stats" in g["lcprep.cli.stats"]  # imported inside the command function
    assert "lcprep.prevention" in g["lcprep.pipeline.units"]  # importlib.import_module("lcprep.prevention")


def test_no_import_cycles():
    assert cycles(graph()) == []


def package_of(module: str) -> str:
    """A module's package row: its first two components (lcprep.build.local -> lcprep.build)."""
    return ".".join(module.split(".")[:2])


def package_graph(g: dict[str, set[str]]) -> dict[str, set[str]]:
    """The module graph collapsed to packages: an edge a -> b for any import from a module of a
    into a module of b (imports inside one package are not edges)."""
    out: dict[str, set[str]] = {}
    for name, targets in g.items():
        src = package_of(name)
        out.setdefault(src, set()).update(package_of(t) for t in targets if package_of(t) != src)
    return out


def test_no_package_import_loops():
    # Data flows down: no package reaches back into one that imports it, even through others.
    assert cycles(package_graph(graph())) == []


def test_package_loop_finder_finds_a_loop():
    # no module-level cycle here (x.m -> y.n, y.k -> x.z), but the packages x and y form a loop
    g = {"p.x.m": {"p.y.n"}, "p.y.n": set(), "p.y.k": {"p.x.z"}, "p.x.z": set()}
    assert cycles(g) == []
    assert cycles(package_graph(g)) == [["p.x", "p.y"]]


def test_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def lcprep_imports_of_lctrain() -> list[tuple[str, str, str]]:
    """(lctrain module, lcprep module, name) of every ``from lcprep... import name`` in lctrain
    (``import lcprep.x`` gives name ``""``)."""
    out = []
    for name, path in modules().items():
        if not name.startswith("lctrain"):
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom) and not node.level and (node.module or "").split(".")[0] == "lcprep":
                out += [(name, node.module, alias.name) for alias in node.names]
            elif isinstance(node, ast.Import):
                out += [(name, alias.name, "") for alias in node.names if alias.name.split(".")[0] == "lcprep"]
    return out


def face_exports(face: str) -> set[str] | None:
    """The names a package face exports (its ``__all__``); None for a kernel module (any public name)."""
    path = modules()[face]
    if path.name != "__init__.py":
        return None
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets):
            return set(ast.literal_eval(node.value))
    return set()


def test_lctrain_imports_lcprep_only_through_its_faces():
    found = lcprep_imports_of_lctrain()
    assert found  # the walk sees them
    bad = sorted(f"{src} imports {mod}{'.' + n if n else ''}" for src, mod, n in found
                 if mod not in LCPREP_FACES or not n or (n.startswith("_") and not n.endswith("__"))
                 or (face_exports(mod) is not None and n not in face_exports(mod)))
    assert bad == []


def test_lctrain_reaches_lcprep_only_through_the_faces_in_the_graph():
    # the graph view of the same rule: function-level and importlib imports included
    bad = sorted(
        f"{name} imports {target}"
        for name, targets in graph().items()
        if name.startswith("lctrain")
        for target in targets
        if target.startswith("lcprep") and target not in LCPREP_FACES
    )
    assert bad == []


def test_design_md_names_every_face_lctrain_uses():
    design = (ROOT / "docs" / "design.md").read_text()
    used = {mod for _, mod, _ in lcprep_imports_of_lctrain()}
    assert sorted(f for f in used if f"`{f}`" not in design) == []
