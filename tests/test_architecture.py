"""The layers of clothcap (issue 15, docs/architecture.md): every module of src/clothcap is
parsed with ``ast``, function-local imports included, and no import may run to a higher
layer, packages may not import each other in a circle, and function-local imports are left
only to the command line (start-up time) and to a few heavy optional libraries, each with
its reason on the line or the line above."""

from __future__ import annotations

import ast
import importlib.util
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "clothcap"

#: Layers, lowest first. A module belongs to the layer of its package (the first name after
#: ``clothcap.``; a top-level module is its own package, ``clothcap`` itself the root
#: package's ``__init__``). ``cli`` is the module cli.py or the package cli/.
LAYERS = (
    ("clothcap", "errors", "progress"),
    ("io",),
    ("pattern", "camera"),
    ("detect", "correspond", "reconstruct", "mesh", "export", "retarget"),  # the algorithms
    ("store",),
    ("stages",),
    ("analysis", "bench", "synth"),
    ("workflow", "demo"),
    ("cli", "__main__"),
)
LAYER = {name: i for i, names in enumerate(LAYERS) for name in names}
ALGORITHMS = set(LAYERS[3])

#: The algorithms import only pattern, camera, io and errors, and these (importer package,
#: imported module prefix), each for its reason.
ALGORITHM_EXCEPTIONS = {
    # MeshIK (paper 5.2) is the mesh's hole filler; retargeting (paper 6.2) drives the same
    # solver with proxy vertices as its constraints: one MeshIK, not a copy.
    ("retarget", "clothcap.mesh.meshik"),
    # Guided detection (correspond.guided) measures the markers the detector missed with the
    # detector's own blob measure; correspond.reference reads the flat cloth's detections.
    ("correspond", "clothcap.detect"),
    # Correspondence triangulates between its iterations (paper section 4: match,
    # reconstruct, prune, for N = 3..0).
    ("correspond", "clothcap.reconstruct"),
}

#: Third-party libraries that may be imported inside a function: slow to import or needed by
#: one format or one command only, so the modules that use them stay quick to import.
HEAVY_OPTIONAL = {
    "mujoco",  # the simulator: only when simulating
    "trimesh",  # about 1 s: only for the studio's obstacle meshes
    "alembic3d",  # Alembic export
    "imath",  # alembic3d's companion
    "pygltflib",  # glTF export
    "pxr",  # USD export
    "distributed",  # Dask scale-out: only with a cluster
    "bvhio",  # BVH motion files: only when retargeting
    "matplotlib",  # pattern printing (the low pattern package stays light)
    "reportlab",  # PDF printing of patterns
}


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _package(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def _is_cli(module: str) -> bool:
    return _package(module) in ("cli", "__main__")


def _top_level_nodes(body):
    """The statements run at import: the module body and its if/try blocks."""
    for node in body:
        yield node
        if isinstance(node, ast.If | ast.Try):
            blocks = [node.body, node.orelse]
            if isinstance(node, ast.Try):
                blocks += [h.body for h in node.handlers] + [node.finalbody]
            for block in blocks:
                yield from _top_level_nodes(block)


@cache
def _imports() -> tuple[tuple[str, str, int, bool, str], ...]:
    """(importing module, imported module, line, function-local?, reason text) for every
    import statement of every module of src/clothcap."""
    out = []
    for path in sorted(PACKAGE.rglob("*.py")):
        source = path.read_text(encoding="utf-8")
        lines = source.splitlines()
        tree = ast.parse(source)
        module = _module_name(path)
        top = {id(n) for n in _top_level_nodes(tree.body)}
        reasons: dict[int, str] = {}  # last line of an import -> its reason
        nodes = [n for n in ast.walk(tree) if isinstance(n, ast.Import | ast.ImportFrom)]
        for node in sorted(nodes, key=lambda n: n.lineno):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = module.rsplit(".", node.level - (path.name == "__init__.py"))[0]
                    targets = [f"{base}.{node.module}" if node.module else base]
                else:
                    targets = [node.module]
            text = "\n".join(lines[node.lineno - 1 : node.end_lineno])
            above = lines[node.lineno - 2].strip() if node.lineno > 1 else ""
            # the comment on the line, or on the line above, or the reason of the import
            # right above (one comment explains a block of imports of the same library)
            reason = (
                (text.split("#", 1)[1] if "#" in text else "")
                or (above[1:] if above.startswith("#") else "")
                or reasons.get(node.lineno - 1, "")
            ).strip()
            reasons[node.end_lineno] = reason
            for target in targets:
                out.append((module, target, node.lineno, id(node) not in top, reason))
    return tuple(out)


def _own(imports):
    return [i for i in imports if i[1] == "clothcap" or i[1].startswith("clothcap.")]


def test_every_package_has_a_layer():
    packages = {_package(m) for m, *_ in _imports()} | {
        _package(t) for _, t, *_ in _own(_imports())
    }
    assert sorted(packages - set(LAYER)) == []


def test_no_import_runs_to_a_higher_layer():
    upward = [
        f"{m}:{line} imports {t}"
        for m, t, line, _, _ in _own(_imports())
        if LAYER[_package(t)] > LAYER[_package(m)]
    ]
    assert upward == []


def test_the_algorithms_import_only_pattern_camera_io_errors_and_the_documented_exceptions():
    across = [
        f"{m}:{line} imports {t}"
        for m, t, line, _, _ in _own(_imports())
        if _package(m) in ALGORITHMS
        and _package(t) in ALGORITHMS
        and _package(t) != _package(m)
        and not any(
            _package(m) == pkg and (t == prefix or t.startswith(prefix + "."))
            for pkg, prefix in ALGORITHM_EXCEPTIONS
        )
    ]
    assert across == []


def test_the_documented_exceptions_are_still_used():
    used = {
        (pkg, prefix)
        for m, t, *_ in _own(_imports())
        for pkg, prefix in ALGORITHM_EXCEPTIONS
        if _package(m) == pkg and (t == prefix or t.startswith(prefix + "."))
    }
    assert used == ALGORITHM_EXCEPTIONS


def _circles(graph: dict[str, set[str]]) -> list[str]:
    """The nodes of ``graph`` that reach themselves."""
    circles = []
    for start in sorted(graph):
        seen, todo = set(), list(graph[start])
        while todo:
            p = todo.pop()
            if p == start:
                circles.append(start)
                break
            if p not in seen:
                seen.add(p)
                todo.extend(graph.get(p, ()))
    return circles


def test_packages_import_each_other_in_no_circle():
    graph: dict[str, set[str]] = {}
    for m, t, *_ in _own(_imports()):
        if _package(m) != _package(t):
            graph.setdefault(_package(m), set()).add(_package(t))
    circles = _circles(graph)
    assert circles == [], {p: sorted(graph[p]) for p in circles}


def test_modules_import_each_other_in_no_circle():
    # e.g. the pants scene does not import the scene registry that hands the pants to it
    modules = {m for m, *_ in _imports()}
    graph: dict[str, set[str]] = {}
    for m, t, *_ in _own(_imports()):
        # "from clothcap.synth import cloth" names the module clothcap.synth.cloth
        graph.setdefault(m, set()).add(t)
    for m, deps in graph.items():
        graph[m] = {d for d in deps if d in modules and d != m}
    # a package's __init__ imports its own modules: only circles through other modules count
    for m in graph:
        graph[m] = {d for d in graph[m] if not (m.startswith(d + ".") or d.startswith(m + "."))}
    circles = _circles(graph)
    assert circles == [], {p: sorted(graph[p]) for p in circles}


def test_function_local_imports_of_clothcap_only_in_the_command_line():
    local = [
        f"{m}:{line} imports {t} inside a function"
        for m, t, line, is_local, _ in _own(_imports())
        if is_local and not _is_cli(m)
    ]
    assert local == []


def test_function_local_third_party_imports_only_heavy_optional_ones_with_a_reason():
    bad = []
    for m, t, line, is_local, reason in _imports():
        if not is_local or _is_cli(m) or t == "clothcap" or t.startswith("clothcap."):
            continue
        if t.split(".")[0] not in HEAVY_OPTIONAL:
            bad.append(f"{m}:{line} imports {t} inside a function (not a heavy optional one)")
        elif not reason:
            bad.append(f"{m}:{line} imports {t} inside a function with no reason comment")
    assert bad == []


def test_benchmarks_import_nothing_from_the_tests():
    bad = []
    for path in sorted((ROOT / "benchmarks").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
                if isinstance(node, ast.ImportFrom)
                else []
            )
            # tests/ (the package) or its helpers as top-level modules (_studio, ...)
            helpers = [n for n in names if n.split(".")[0] == "tests"]
            helpers += [n for n in names if n.startswith("_") and not n.startswith("__")]
            bad += [f"{path.name}:{node.lineno} imports {n}" for n in helpers]
    assert bad == []


@cache
def _numpydoc_gaps():
    """``tools/numpydoc_gaps.py`` (tools/ is not a package: loaded by path)."""
    path = ROOT / "tools" / "numpydoc_gaps.py"
    spec = importlib.util.spec_from_file_location("numpydoc_gaps", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_public_function_documents_its_parameters():
    # issue 15: the public API renders as documentation; a public function (in its module's
    # __all__, cli/ aside) that takes arguments has a numpydoc Parameters section.
    gaps = _numpydoc_gaps().gaps()
    missing = [f"{module}: {', '.join(names)}" for module, names in gaps.items()]
    assert missing == [], "public functions without a numpydoc Parameters section:\n" + (
        "\n".join(missing)
    )


def test_every_public_class_documents_its_fields():
    # A public dataclass has a numpydoc Attributes (or Parameters) section; a public class
    # whose constructor takes arguments documents them in a Parameters section.
    gaps = _numpydoc_gaps().class_gaps()
    missing = [f"{module}: {', '.join(names)}" for module, names in gaps.items()]
    assert missing == [], "public classes without a numpydoc Attributes/Parameters section:\n" + (
        "\n".join(missing)
    )
