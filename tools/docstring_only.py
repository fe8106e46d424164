"""Check that the work tree differs from a git revision in docstrings only.

For every ``.py`` file under ``src/`` that changed since ``BASE_REV``, compare ``ast.dump`` of
the module with every docstring (module, class and function) removed, between ``BASE_REV`` and
the work tree. Exit 1 and name the files whose code changed, 0 when only docstrings did.

    python tools/docstring_only.py f7b6cc0
"""

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _strip_docstrings(tree: ast.AST) -> ast.AST:
    """Remove the docstring of the module and of every class and function in ``tree``."""
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if (
                body
                and isinstance(body[0], ast.Expr)
                and isinstance(body[0].value, ast.Constant)
                and isinstance(body[0].value.value, str)
            ):
                node.body = body[1:] or [ast.Pass()]
    return tree


def code_dump(source: str) -> str:
    """``ast.dump`` of ``source`` with its docstrings removed.

    Parameters
    ----------
    source : str
        Python source text.

    Returns
    -------
    str
        The dump, without line and column attributes.
    """
    return ast.dump(_strip_docstrings(ast.parse(source)))


def changed_files(base_rev: str) -> list[str]:
    """The ``.py`` files under ``src/`` that differ between ``base_rev`` and the work tree.

    Parameters
    ----------
    base_rev : str
        A git revision.

    Returns
    -------
    list of str
        Paths relative to the repository root (added, modified and deleted files).
    """
    out = subprocess.run(
        ["git", "diff", "--name-only", base_rev, "--", "src/"],
        cwd=ROOT,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    untracked = subprocess.run(
        ["git", "ls-files", "--others", "--exclude-standard", "--", "src/"],
        cwd=ROOT,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    names = set(out.split()) | set(untracked.split())
    return sorted(n for n in names if n.endswith(".py"))


def code_changes(base_rev: str) -> tuple[list[str], list[str]]:
    """The changed files, and those among them whose code (not just docstrings) changed.

    Parameters
    ----------
    base_rev : str
        A git revision.

    Returns
    -------
    changed : list of str
        Every changed ``.py`` under ``src/``.
    code_changed : list of str
        Those whose module differs with docstrings removed (or that were added or deleted).
    """
    changed = changed_files(base_rev)
    bad = []
    for name in changed:
        old = subprocess.run(
            ["git", "show", f"{base_rev}:{name}"], cwd=ROOT, capture_output=True, text=True
        )
        path = ROOT / name
        if old.returncode != 0 or not path.exists():
            bad.append(name)
            continue
        if code_dump(old.stdout) != code_dump(path.read_text()):
            bad.append(name)
    return changed, bad


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python tools/docstring_only.py BASE_REV")
    changed, bad = code_changes(sys.argv[1])
    for name in bad:
        print(f"code changed: {name}")
    print(
        f"{len(changed)} changed .py files under src/ since {sys.argv[1]}, "
        f"{len(changed) - len(bad)} docstring-only, {len(bad)} with code changes"
    )
    sys.exit(1 if bad else 0)
