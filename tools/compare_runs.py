"""Compare every stage output of two processed captures: the check that a refactor changes
no result.

    python tools/compare_runs.py BEFORE AFTER [--json]

Both folders are ``clothcap run`` outputs of the same inputs (made by two versions of the
code). Every file under the stage folders (``detect/``, ``correspond/``, ``mesh/``,
``export/``, ``retarget/``) and the top-level results is compared:

- ``.npz``: every array, exactly (NaN equal to NaN), and the same array names; JSON strings
  stored in them (``meta``) as documents, like ``.json`` files;
- ``.json`` / ``.toml``: the parsed documents, ignoring keys that hold wall-clock times
  (``*seconds*``, ``*time*``, ``written``, ``elapsed``, ...) and ``timings.json`` as a whole;
- input fingerprints (``inputs``) are left out: they hash the footage files' modification
  times, which a copy changes. Check them separately: the new code rerun on BEFORE itself
  (``clothcap run BEFORE``) must find every stage up to date;
- export files: read back with ``clothcap.export.read_mesh_sequence`` and compared as
  arrays (their bytes may hold a creation date);
- ``report.html``: the 3D viewer's data (``viewer-data``: meshes, UVs, texture, flags);
- anything else: bytes.

Exit status 0 when everything is identical, 1 otherwise (each difference is listed).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import tomllib
from pathlib import Path

import numpy as np

STAGES = ("detect", "correspond", "mesh", "export", "retarget")
TOP = ("report.html", "evaluation.json", "pattern.json")
_CLOCK_KEY = re.compile(r"second|time|written|elapsed|date|duration|cpu|wall|per_s|^inputs$")
_EXPORT_SUFFIX = {".usd": "usd", ".usda": "usd", ".usdc": "usd", ".abc": "abc", ".glb": "glb"}
_EXPORT_SUFFIX |= {".gltf": "gltf", ".pc2": "pc2", ".mdd": "mdd"}


def _strip_clock(doc):
    if isinstance(doc, dict):
        return {k: _strip_clock(v) for k, v in doc.items() if not _CLOCK_KEY.search(str(k))}
    if isinstance(doc, list):
        return [_strip_clock(v) for v in doc]
    return doc


def _same_arrays(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape or a.dtype != b.dtype:
        return False
    if a.dtype.kind in "fc":
        return bool(np.array_equal(a, b, equal_nan=True))
    return bool(np.array_equal(a, b))


def _documents(a: np.ndarray, b: np.ndarray):
    """Two arrays, or the clock-free documents when both are JSON strings."""
    if a.dtype.kind == "U" and b.dtype.kind == "U" and a.ndim == 0:
        try:
            return np.array(json.dumps(_strip_clock(json.loads(str(a))), sort_keys=True)), np.array(
                json.dumps(_strip_clock(json.loads(str(b))), sort_keys=True)
            )
        except ValueError:
            pass
    return a, b


def _compare_npz(a: Path, b: Path) -> list[str]:
    with np.load(a, allow_pickle=False) as za, np.load(b, allow_pickle=False) as zb:
        names_a, names_b = set(za.files), set(zb.files)
        problems = [f"arrays only in one: {sorted(names_a ^ names_b)}"] if names_a ^ names_b else []
        for n in sorted((names_a & names_b) - {"inputs"}):
            if not _same_arrays(*_documents(za[n], zb[n])):
                problems.append(f"array {n!r} differs")
    return problems


def _compare_export(a: Path, b: Path, fmt: str) -> list[str]:
    from clothcap.export import read_mesh_sequence  # only when exports are compared

    sa, sb = read_mesh_sequence(a, fmt), read_mesh_sequence(b, fmt)
    problems = []
    for field in ("vertices", "faces", "flags", "frames", "uvs"):
        va, vb = getattr(sa, field, None), getattr(sb, field, None)
        if (va is None) != (vb is None) or (va is not None and not _same_arrays(va, vb)):
            problems.append(f"{field} differs")
    return problems


def _compare_html(a: Path, b: Path) -> list[str]:
    def viewer_data(p):
        m = re.search(r'<script[^>]*id="viewer-data"[^>]*>(.*?)</script>', p.read_text(), re.S)
        return None if m is None else m.group(1)

    return [] if viewer_data(a) == viewer_data(b) else ["the 3D viewer's data differs"]


def compare_file(a: Path, b: Path) -> list[str]:
    """Differences between two versions of one output file (empty: identical)."""
    suffix = a.suffix.lower()
    if suffix == ".npz":
        return _compare_npz(a, b)
    if suffix == ".json":
        same = _strip_clock(json.loads(a.read_text())) == _strip_clock(json.loads(b.read_text()))
        return [] if same else ["document differs"]
    if suffix == ".toml":
        da, db = (tomllib.loads(p.read_text()) for p in (a, b))
        return [] if _strip_clock(da) == _strip_clock(db) else ["document differs"]
    if suffix in _EXPORT_SUFFIX:
        return (
            []
            if a.read_bytes() == b.read_bytes()
            else _compare_export(a, b, _EXPORT_SUFFIX[suffix])
        )
    if suffix == ".html":
        return _compare_html(a, b)
    return [] if a.read_bytes() == b.read_bytes() else ["bytes differ"]


def _outputs(root: Path) -> set[str]:
    files = {str(p.relative_to(root)) for s in STAGES for p in (root / s).rglob("*") if p.is_file()}
    files |= {name for name in TOP if (root / name).is_file()}
    return {f for f in files if ".tmp-" not in f and not f.endswith(".lock")}


def compare_runs(before: Path, after: Path) -> dict[str, list[str]]:
    """Every difference between two processed captures, by relative file path."""
    fa, fb = _outputs(before), _outputs(after)
    out = {f: ["only in " + str(before if f in fa else after)] for f in sorted(fa ^ fb)}
    for f in sorted(fa & fb):
        problems = compare_file(before / f, after / f)
        if problems:
            out[f] = problems
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("before", type=Path)
    parser.add_argument("after", type=Path)
    parser.add_argument("--json", action="store_true", help="print the differences as JSON")
    args = parser.parse_args(argv)
    diffs = compare_runs(args.before, args.after)
    n_files = len(_outputs(args.before) | _outputs(args.after))
    if args.json:
        print(json.dumps({"files": n_files, "differences": diffs}, indent=1))
    else:
        for f, problems in diffs.items():
            print(f"{f}: {'; '.join(problems)}")
        print(f"{n_files} output files, {len(diffs)} differ")
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main())
