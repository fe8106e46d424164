"""List the public functions (in their module's ``__all__``) whose docstring has no numpydoc
``Parameters`` section: the docstrings issue 15 still asks to convert.

    python tools/numpydoc_gaps.py
"""

import ast
import collections
from pathlib import Path

SRC = Path(__file__).resolve().parent.parent / "src" / "clothcap"


def gaps() -> dict[str, list[str]]:
    """Module path -> names of its public functions that take arguments but document no
    ``Parameters`` section (cli/ left out: click documents its commands)."""
    out = collections.defaultdict(list)
    for path in sorted(SRC.rglob("*.py")):
        if "cli" in path.relative_to(SRC).parts:
            continue
        tree = ast.parse(path.read_text())
        public = None
        for node in tree.body:
            targets = getattr(node, "targets", [])
            if isinstance(node, ast.Assign) and any(
                getattr(t, "id", "") == "__all__" for t in targets
            ):
                public = set(ast.literal_eval(node.value))
        for node in tree.body:
            if not isinstance(node, ast.FunctionDef) or node.name.startswith("_"):
                continue
            if public is not None and node.name not in public:
                continue
            if node.args.args and "Parameters" not in (ast.get_docstring(node) or ""):
                out[str(path.relative_to(SRC.parent))].append(node.name)
    return out


if __name__ == "__main__":
    found = gaps()
    for module, names in found.items():
        print(f"{module}: {', '.join(names)}")
    print(f"{sum(map(len, found.values()))} public functions without a Parameters section")
