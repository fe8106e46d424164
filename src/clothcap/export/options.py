"""The export formats and the checks on an export's options: its format, name and path.

An export's ``name`` is any text (``check_export_name``): formats that need an identifier get
``export_identifier(name)``, file names get ``export_file_stem(name)`` (never a path outside
the folder), and formats with free-text names keep it unchanged.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from clothcap.errors import ClothcapError

__all__ = [
    "FLAG_FORMATS",
    "FORMATS",
    "FORMAT_ALIASES",
    "SEQUENCE_FORMATS",
    "TEXTURE_FORMATS",
    "UV_FORMATS",
    "check_export_name",
    "check_export_options",
    "check_suffix",
    "default_export_path",
    "export_file_stem",
    "export_identifier",
    "format_key",
]

#: Export formats by name, with the files they write.
FORMATS = {
    "usd": "one .usd/.usda/.usdc file",
    "abc": "one Alembic .abc file (Ogawa)",
    "pc2": "one PC2 point cache (.pc2), positions only",
    "mdd": "one MDD point cache (.mdd), positions only",
    "obj": "a folder of STEM_NNNNNN.obj, one per frame, with STEM.mtl and STEM_print.png",
    "ply": "a folder of STEM_NNNNNN.ply, one per frame (binary)",
    "glb": "one binary glTF (.glb) with a morph target per frame",
}
#: Formats that carry the per-vertex flags.
FLAG_FORMATS = frozenset({"usd", "abc", "ply", "glb"})
#: Formats that carry per-face-corner UVs, and those that also write the texture.
UV_FORMATS = frozenset({"usd", "abc", "obj", "glb"})
TEXTURE_FORMATS = frozenset({"usd", "obj", "glb"})
#: Other names of the formats (``--format alembic``), by the key they stand for.
FORMAT_ALIASES = {"alembic": "abc", "gltf": "glb", "usda": "usd", "usdc": "usd"}
_CONTROL_RE = re.compile(r"[\x00-\x1f\x7f]")
_NAME_MAX = 200
#: Formats that write a folder of one file per frame.
SEQUENCE_FORMATS = frozenset({"obj", "ply"})
_SUFFIXES = {
    "usd": (".usd", ".usda", ".usdc"),
    "abc": (".abc",),
    "pc2": (".pc2",),
    "mdd": (".mdd",),
    "glb": (".glb",),
}
_TITLES = {"usd": "USD", "abc": "Alembic", "pc2": "PC2", "mdd": "MDD", "glb": "glTF (binary)"}


def check_export_name(name) -> str:
    """The name of an export, as the user gave it (a capture's name, ``--name``).

    Parameters
    ----------
    name : str, any non-empty text without control characters (spaces, dashes, dots, slashes
        and non-ASCII letters are all fine: each format gets a form it can hold)

    Returns
    -------
    str, ``name`` unchanged

    Raises
    ------
    ClothcapError
        When the name is empty, not text, holds control characters or is too long.
    """
    if not isinstance(name, str) or not name.strip():
        raise ClothcapError(f"an export name must be non-empty text, got {name!r}")
    if _CONTROL_RE.search(name):
        raise ClothcapError(f"an export name must not hold control characters, got {name!r}")
    if len(name) > _NAME_MAX:
        raise ClothcapError(f"an export name must be at most {_NAME_MAX} characters long")
    return name


def export_identifier(name: str) -> str:
    """``name`` as an identifier (``[A-Za-z_][A-Za-z0-9_]*``), for USD prim names.

    Every other character becomes ``_``; a leading digit gets a ``_`` prefix
    (``take 1`` -> ``take_1``, ``2024-05-01_take1`` -> ``_2024_05_01_take1``).

    Parameters
    ----------
    name : str, an export name (``check_export_name``)

    Returns
    -------
    str
    """
    ident = re.sub(r"[^A-Za-z0-9_]", "_", check_export_name(name))
    return "_" + ident if ident[0].isdigit() else ident


def export_file_stem(name: str) -> str:
    """``name`` as one file name component: no path separators, no leading dots.

    Letters (any script), digits, spaces, ``_``, ``-`` and ``.`` are kept; anything else
    becomes ``_``, so ``../../escaped`` -> ``___.._escaped`` names a file inside the folder.

    Parameters
    ----------
    name : str, an export name (``check_export_name``)

    Returns
    -------
    str, non-empty, without path separators
    """
    stem = re.sub(r"[^\w .-]", "_", check_export_name(name)).strip(" ")
    stem = re.sub(r"^\.+", lambda m: "_" * len(m.group()), stem)
    return stem or "_"


def format_key(fmt) -> str:
    """The ``FORMATS`` key of ``fmt`` (a key or an alias such as ``alembic``, ``gltf``).

    Parameters
    ----------
    fmt : str, a format name, any case

    Returns
    -------
    str, a key of ``FORMATS``

    Raises
    ------
    ClothcapError
        For an unknown format.
    """
    key = FORMAT_ALIASES.get(str(fmt).lower(), str(fmt).lower())
    if key not in FORMATS:
        raise ClothcapError(f"unknown export format {fmt!r}; choose from {sorted(FORMATS)}")
    return key


def default_export_path(folder: str | os.PathLike, fmt: str, name: str) -> Path:
    """Where an export of ``fmt`` named ``name`` goes in ``folder`` by default.

    Files: ``FOLDER/STEM.EXT`` (``STEM = export_file_stem(name)``); the obj and ply
    sequences each get their own folder, ``FOLDER/STEM_obj/`` and ``FOLDER/STEM_ply/``, so
    both can be exported side by side. The path is always directly inside ``folder``.

    Parameters
    ----------
    folder : the export folder (``CAPTURE/export``)
    fmt : the format
    name : the export's name

    Returns
    -------
    Path

    Raises
    ------
    ClothcapError
        When the name does not name a file inside the folder.
    """
    key, stem = format_key(fmt), export_file_stem(name)
    path = Path(folder) / (f"{stem}_{key}" if key in SEQUENCE_FORMATS else f"{stem}.{key}")
    if path.parent != Path(folder) or path.name in ("", ".", ".."):
        raise ClothcapError(f"export name {name!r} does not name a file inside {folder}")
    return path


def check_export_options(fmt, name, out: str | os.PathLike | None = None) -> tuple[str, str]:
    """Check an export's options before any work is done; raise ClothcapError if one is bad.

    Parameters
    ----------
    fmt : an export format (``FORMATS`` key or alias)
    name : the export's name (``check_export_name``)
    out : the file (folder for obj/ply) to write, or None for the default

    Returns
    -------
    (key, name) : the format's ``FORMATS`` key and the name unchanged

    Raises
    ------
    ClothcapError
        For an unknown format or a bad name, an output of the wrong suffix, a file where the
        format writes a folder or the other way round, or an output whose parent is not a
        folder.
    """
    key, name = format_key(fmt), check_export_name(name)
    if out is not None:
        out = Path(out)
        if key in SEQUENCE_FORMATS:
            if out.exists() and not out.is_dir():
                raise ClothcapError(f"{out}: exists and is not a folder (a {key} export is one)")
        else:
            check_suffix(out, key)
            if out.is_dir():
                raise ClothcapError(f"{out}: is a folder; a {key} export is one file")
        for parent in out.parents:
            if parent.exists():
                if not parent.is_dir():
                    raise ClothcapError(f"cannot write {out}: {parent} is not a folder")
                break
    return key, name


def check_suffix(path: str | os.PathLike, key: str) -> Path:
    """Check that a one-file export's ``path`` ends in one of its format's suffixes.

    Parameters
    ----------
    path : the file to write
    key : a one-file ``FORMATS`` key (usd, abc, pc2, mdd, glb)

    Returns
    -------
    Path, ``path``

    Raises
    ------
    ClothcapError
        When the path does not end in one of the format's suffixes.
    """
    path, suffixes = Path(path), _SUFFIXES[key]
    if path.suffix.lower() not in suffixes:
        raise ClothcapError(f"{path}: a {_TITLES[key]} export must end in {' or '.join(suffixes)}")
    return path
