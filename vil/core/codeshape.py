"""The shape of the code, read from the source with `ast` (nothing is imported or run):

    python -m vil.codeshape            # longest functions, import circles, layer violations, YAML read by path

- `import_graph()`: module -> the `vil` modules it imports, function-level imports included (an
  import inside a function is still a dependency; hiding it there only hides a circle).
- `cycles()`: the import circles (strongly connected components with more than one module).
- `layer_violations()`: imports that go up the layers of `LAYERS` (README, *Architecture*).
- `functions()`: every function with its length in lines.
- `yaml_readers()`: files under `vil/` that open one of the project's config files by path.
- `module_lines()`: every module's length in lines; `local_imports()`: imports inside functions, per
  module (each one a dependency the module's header does not show).
"""

from __future__ import annotations

import argparse
import ast
from dataclasses import dataclass
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1]  # the vil package (this file is vil/core/codeshape.py)

# Layers, lowest first: a module may import its own layer and the layers below it, never above.
# (Matched by the longest prefix; `vil.core.codeshape` itself imports nothing of `vil`.)
LAYERS: tuple[tuple[str, ...], ...] = (
    ("vil.core",),  # foundations: files, configs, expected errors, devices, start-up checks, figures
    ("vil.sim",),  # the simulated world, its cameras and viewpoints
    (
        "vil.data",
        "vil.align",
        "vil.hardware.actions",
        "vil.hardware.calibration",
        "vil.hardware.recorder",
        "vil.hardware.session",
        "vil.hardware.slam",
        "vil.hardware.sync",
        "vil.hardware.tracking",
        "vil.hardware.trigger_calibration",
        "vil.hardware.trigger_log",
    ),  # episodes, datasets, frames, demonstrations, LeRobot; alignment; the handheld rig's recordings
    ("vil.models",),  # backbones, encoders, policies, the Lightning module, normaliser, policy files
    ("vil.training",),  # data module, feature caches, fitting, pretraining, a run folder's identity
    ("vil.evaluate", "vil.hardware.deploy"),  # evaluation of policies in sim; deployment on the robot
    ("vil.cells",),  # a sweep's cells: train, evaluate, record
    ("vil.table", "vil.report"),  # tables and reports of the cells
    ("vil.cli",),  # the entry points behind the `vil` command
    ("vil", "vil.table.__main__"),  # the package, `python -m vil` and the `python -m vil.<command>` aliases
)


def _module_name(path: Path, root: Path) -> str:
    rel = path.relative_to(root.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _sources(root: Path = PACKAGE) -> dict[str, Path]:
    return {_module_name(p, root): p for p in sorted(root.rglob("*.py"))}


def _resolve(module: str, is_package: bool, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def import_graph(root: Path = PACKAGE) -> dict[str, set[str]]:
    """module -> the package's modules it imports anywhere in its source (module-level or not)."""
    sources = _sources(root)
    known = set(sources)
    graph: dict[str, set[str]] = {m: set() for m in sources}
    for module, path in sources.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        is_package = path.name == "__init__.py"
        for node in ast.walk(tree):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = _resolve(module, is_package, node)
                targets = [f"{base}.{a.name}" for a in node.names] + [base]
            for t in targets:
                # the deepest known module the name falls in (`from vil.sim import env` -> vil.sim.env)
                while t and t not in known:
                    t = t.rpartition(".")[0]
                if t and t != module and not (t == root.name and not targets[0].startswith(root.name)):
                    graph[module].add(t)
    for module in graph:  # importing a package's submodule runs the package: not an edge to count
        graph[module] = {t for t in graph[module] if not module.startswith(t + ".")}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import circles: strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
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
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(out)


def layer_of(module: str) -> int:
    best, layer = -1, len(LAYERS)
    for i, prefixes in enumerate(LAYERS):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and len(p) > best:
                best, layer = len(p), i
    return layer


def layer_violations(graph: dict[str, set[str]]) -> list[tuple[str, str]]:
    """(importer, imported) pairs where the imported module sits in a higher layer."""
    return sorted((a, b) for a, bs in graph.items() for b in bs if layer_of(b) > layer_of(a))


@dataclass(frozen=True)
class Function:
    module: str
    name: str
    lines: int


def functions(root: Path = PACKAGE) -> list[Function]:
    """Every function and method, longest first."""
    out = []
    for module, path in _sources(root).items():
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                out.append(Function(module, node.name, node.end_lineno - node.lineno + 1))
    return sorted(out, key=lambda f: (-f.lines, f.module, f.name))


def module_lines(root: Path = PACKAGE) -> dict[str, int]:
    """module -> its length in lines, longest first."""
    sizes = {m: len(p.read_text().splitlines()) for m, p in _sources(root).items()}
    return dict(sorted(sizes.items(), key=lambda kv: (-kv[1], kv[0])))


def local_imports(root: Path = PACKAGE) -> dict[str, int]:
    """module -> how many import statements sit inside its functions (not at module level)."""
    out: dict[str, int] = {}
    for module, path in _sources(root).items():
        tree = ast.parse(path.read_text(), filename=str(path))
        n = 0
        for fn in ast.walk(tree):
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n += sum(isinstance(x, (ast.Import, ast.ImportFrom)) for x in ast.walk(fn))
        if n:
            out[module] = n
    return dict(sorted(out.items(), key=lambda kv: (-kv[1], kv[0])))


def name_clashes(graph: dict[str, set[str]] | None = None) -> list[list[str]]:
    """Library modules (and packages) that share a name on different floors, e.g. `vil.data.episode`
    and `vil.evaluate.episode`. The command layer (`vil.cli.*`, the `python -m vil.<command>`
    aliases, `__main__`) is named by the commands themselves and is left out."""
    graph = import_graph() if graph is None else graph
    by_name: dict[str, list[str]] = {}
    for m in graph:
        last = m.rsplit(".", 1)[-1]
        if last == "__main__" or layer_of(m) >= layer_of("vil.cli"):  # the command layer and above
            continue
        by_name.setdefault(last, []).append(m)
    return [sorted(ms) for _, ms in sorted(by_name.items()) if len(ms) > 1]


def yaml_readers(
    root: Path = PACKAGE, allowed: tuple[str, ...] = ("vil.core.config",)
) -> dict[str, list[int]]:
    """Modules that read one of the project's own config files by path: a call to a YAML loader
    (`OmegaConf.load`, `yaml.safe_load`, ...) in a module that also names `CONF_DIR` or a `conf/`
    path. A run folder's saved `config.yaml` is a record, not a config source, and is not counted."""
    loaders = {"load", "safe_load", "full_load"}
    found: dict[str, list[int]] = {}
    for module, path in _sources(root).items():
        if module in allowed:
            continue
        text = path.read_text()
        names_conf = "CONF_DIR" in text or '"conf"' in text or "'conf'" in text or "conf/" in text
        if not names_conf:
            continue
        lines = []
        tree = ast.parse(text)
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
                owner = node.func.value
                owner_name = owner.id if isinstance(owner, ast.Name) else ""
                if node.func.attr in loaders and owner_name in {"OmegaConf", "yaml"}:
                    lines.append(node.lineno)
        if lines and _names_conf_dir(tree):
            found[module] = lines
    return found


def _names_conf_dir(tree: ast.AST) -> bool:
    """`CONF_DIR` used anywhere but as an entry point's `@hydra.main(config_path=str(CONF_DIR))`
    (which hands the folder to Hydra, the one composer, rather than reading a file)."""
    in_decorators = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef):
            for dec in node.decorator_list:
                in_decorators.update(id(n) for n in ast.walk(dec))
    return any(
        isinstance(n, ast.Name) and n.id == "CONF_DIR" and id(n) not in in_decorators for n in ast.walk(tree)
    )


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--top", type=int, default=10, help="how many of the longest functions to list")
    ap.add_argument("--long", type=int, default=80, help="a function longer than this counts as long")
    ap.add_argument("--module-limit", type=int, default=600, help="a module longer than this counts as large")
    args = ap.parse_args(argv)
    sizes = module_lines()
    big = [(m, n) for m, n in sizes.items() if n > args.module_limit]
    largest = next(iter(sizes.items()))
    print(
        f"modules: {len(sizes)}; largest: {largest[0]} ({largest[1]} lines); over {args.module_limit} lines: {len(big)}"
    )
    for m, n in big:
        print(f"  {n:5d}  {m}")
    nested = local_imports()
    print(f"function-level imports: {sum(nested.values())} in {len(nested)} modules")
    readme = PACKAGE.parent / "README.md"
    if readme.is_file():
        print(f"README lines: {len(readme.read_text().splitlines())}")
    fs = functions()
    graph = import_graph()
    circles = cycles(graph)
    ups = layer_violations(graph)
    readers = yaml_readers()
    print(f"functions: {len(fs)}; over {args.long} lines: {sum(f.lines > args.long for f in fs)}")
    for f in fs[: args.top]:
        print(f"  {f.lines:4d}  {f.module}.{f.name}")
    print(f"import circles: {len(circles)}")
    for c in circles:
        print("  " + " <-> ".join(c))
    print(f"imports up the layers: {len(ups)}")
    for a, b in ups:
        print(f"  {a} -> {b}")
    clashes = name_clashes(graph)
    print(f"library modules named alike on different floors: {len(clashes)}")
    for ms in clashes:
        print("  " + " / ".join(ms))
    print(f"modules reading conf/ YAML by path (besides vil.core.config): {len(readers)}")
    for m, ls in sorted(readers.items()):
        print(f"  {m}: lines {', '.join(map(str, ls))}")


if __name__ == "__main__":
    main()
