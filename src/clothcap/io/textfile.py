"""Reading the capture's TOML and JSON files with errors that name the file.

The text-file counterpart of ``clothcap.io.npzfile.read_npz``: a missing or unreadable file
(no such file, no permission, not UTF-8, a syntax error) is one ``ClothcapError``
``PATH: problem``; checking what the document holds is the caller's job.
"""

from __future__ import annotations

import json
import os
import tomllib
from pathlib import Path
from typing import Any

from clothcap.errors import ClothcapError

__all__ = ["read_json", "read_toml"]


def read_toml(
    path: str | os.PathLike,
    what: str,
    *,
    not_found: str | None = None,
    unreadable: str | None = None,
) -> dict[str, Any]:
    """The document of a TOML file.

    Parameters
    ----------
    path : the file
    what : str, what the file is, for the messages (``"calibration file"``):
        ``PATH: WHAT not found``, ``PATH: not a readable WHAT (why)``
    not_found, unreadable : str or None, other wordings of those two messages (what follows
        ``PATH: ``; the parser's reason follows ``unreadable`` in brackets)

    Returns
    -------
    dict, the parsed document

    Raises
    ------
    ClothcapError
        Naming the file when it is missing or not readable TOML.

    Examples
    --------
    >>> read_toml("missing.toml", "capture file")  # doctest: +SKIP
    Traceback (most recent call last):
    clothcap.errors.ClothcapError: missing.toml: capture file not found
    """
    path = Path(path)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ClothcapError(f"{path}: {not_found or f'{what} not found'}") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ClothcapError(f"{path}: {unreadable or f'not a readable {what}'} ({exc})") from None


def read_json(
    path: str | os.PathLike,
    what: str,
    *,
    not_found: str | None = None,
    unreadable: str | None = None,
) -> Any:
    """The document of a JSON file.

    Parameters
    ----------
    path : the file
    what : str, what the file is, for the messages (``"pattern file"``):
        ``PATH: WHAT not found``, ``PATH: not a readable WHAT (why)``
    not_found, unreadable : str or None, other wordings of those two messages (what follows
        ``PATH: ``; the parser's reason follows ``unreadable`` in brackets)

    Returns
    -------
    the parsed document (a dict for the capture's files)

    Raises
    ------
    ClothcapError
        Naming the file when it is missing or not readable JSON.
    """
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ClothcapError(f"{path}: {not_found or f'{what} not found'}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ClothcapError(f"{path}: {unreadable or f'not a readable {what}'} ({exc})") from None
