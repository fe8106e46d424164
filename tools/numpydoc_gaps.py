"""List the public functions (in their module's ``__all__``) whose docstring has no numpydoc
``Parameters`` section, and the public classes whose fields or constructor arguments are
undocumented: the docstrings issue 15 asked to convert.

    python tools/numpydoc_gaps.py

``tests/test_architecture.py`` runs ``gaps()`` and ``class_gaps()`` and fails when either
finds any.
"""

import ast
import collections
import re
from pathlib import Path

SRC = Path(__file__).resolve().parent.parent / "src" / "clothcap"

#: A numpydoc section header: the title on its own line, underlined by dashes.
_PARAMETERS = re.compile(r"^[ \t]*Parameters[ \t]*\n[ \t]*-{3,}[ \t]*$", re.MULTILINE)
_ATTRIBUTES = re.compile(r"^[ \t]*(Attributes|Parameters)[ \t]*\n[ \t]*-{3,}[ \t]*$", re.MULTILINE)


def _public_names(tree: ast.Module) -> set[str] | None:
    """The module's ``__all__``, or None when it has none (then every name without a leading
    underscore is public)."""
    for node in tree.body:
        targets = getattr(node, "targets", [])
        if isinstance(node, ast.Assign) and any(getattr(t, "id", "") == "__all__" for t in targets):
            return set(ast.literal_eval(node.value))
    return None


def _takes_arguments(node: ast.FunctionDef) -> bool:
    """Whether the function has any parameter (positional, keyword-only, ``*args`` or
    ``**kwargs``)."""
    a = node.args
    return bool(a.posonlyargs or a.args or a.kwonlyargs or a.vararg or a.kwarg)


def gaps() -> dict[str, list[str]]:
    """Public functions that take arguments but document no ``Parameters`` section.

    cli/ is left out: click documents its commands.

    Returns
    -------
    dict of str to list of str
        Module path (relative to ``src/``) -> names of its undocumented public functions, in
        file order; empty when every public function has the section.
    """
    out = collections.defaultdict(list)
    for path in sorted(SRC.rglob("*.py")):
        if "cli" in path.relative_to(SRC).parts:
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        public = _public_names(tree)
        for node in tree.body:
            if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            if node.name.startswith("_") or (public is not None and node.name not in public):
                continue
            if _takes_arguments(node) and not _PARAMETERS.search(ast.get_docstring(node) or ""):
                out[str(path.relative_to(SRC.parent))].append(node.name)
    return dict(out)


def class_gaps() -> dict[str, list[str]]:
    """Public classes whose fields or constructor arguments have no numpydoc section.

    A class with annotated fields (a dataclass) needs an ``Attributes`` (or ``Parameters``)
    section; a class whose ``__init__`` takes arguments needs a ``Parameters`` section in
    the class docstring or in ``__init__``'s. cli/ is left out.

    Returns
    -------
    dict of str to list of str
        Module path (relative to ``src/``) -> names of its undocumented public classes, in
        file order; empty when every public class documents them.
    """
    out = collections.defaultdict(list)
    for path in sorted(SRC.rglob("*.py")):
        if "cli" in path.relative_to(SRC).parts:
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        public = _public_names(tree)
        for node in tree.body:
            if not isinstance(node, ast.ClassDef):
                continue
            if node.name.startswith("_") or (public is not None and node.name not in public):
                continue
            doc = ast.get_docstring(node) or ""
            fields = any(isinstance(s, ast.AnnAssign) for s in node.body)
            init = next(
                (s for s in node.body if isinstance(s, ast.FunctionDef) and s.name == "__init__"),
                None,
            )
            if fields and not _ATTRIBUTES.search(doc):
                out[str(path.relative_to(SRC.parent))].append(node.name)
            elif init is not None:
                a = init.args
                takes = len(a.posonlyargs) + len(a.args) > 1 or a.kwonlyargs or a.vararg or a.kwarg
                init_doc = ast.get_docstring(init) or ""
                if takes and not (_PARAMETERS.search(doc) or _PARAMETERS.search(init_doc)):
                    out[str(path.relative_to(SRC.parent))].append(node.name)
    return dict(out)


if __name__ == "__main__":
    found = gaps()
    for module, names in found.items():
        print(f"{module}: {', '.join(names)}")
    print(f"{sum(map(len, found.values()))} public functions without a Parameters section")
    found = class_gaps()
    for module, names in found.items():
        print(f"{module}: {', '.join(names)}")
    print(
        f"{sum(map(len, found.values()))} public classes without an Attributes/Parameters section"
    )
