"""The fingerprint: a short hex digest of what a stored result was made from.

Every stage output of a capture records the fingerprint of its inputs (``inputs`` in its
file; docs/formats.md): a result whose recorded fingerprint is not what its inputs give now
is out of date. This is the one routine that computes them (the store's stage inputs, the
mesh windows' parts). It lives in ``io`` so that the algorithms (``mesh.windows``) may use it
too; ``clothcap.store`` re-exports it.
"""

from __future__ import annotations

import hashlib

import numpy as np

#: Hex digits kept of the SHA-256 digest.
FINGERPRINT_DIGITS = 32

#: How parts are encoded before hashing: ``nested`` (type-tagged, recursing into lists,
#: tuples and dicts; what the store records) and ``flat`` (each part's ``repr``, or an
#: array's raw bytes, then a NUL; what the mesh windows' parts record). Both are kept so that
#: every stored fingerprint stays what it was.
ENCODINGS = ("nested", "flat")


def fingerprint(*parts, encoding: str = "nested") -> str:
    """The hex SHA-256 fingerprint (first 32 digits) of numbers, strings and arrays.

    Parameters
    ----------
    *parts
        Numbers, strings, NumPy arrays and (``nested``) lists, tuples and dicts of them.
    encoding : {"nested", "flat"}
        ``nested``: each value tagged with its type (arrays with their dtype and shape),
        containers recursed into, dict keys sorted. ``flat``: each part's ``repr`` (an
        array's raw bytes) followed by a NUL byte.

    Returns
    -------
    str
        32 hex digits.

    Examples
    --------
    >>> fingerprint("mesh", 48, np.zeros(3)) == fingerprint("mesh", 48, np.zeros(3))
    True
    >>> fingerprint(1) == fingerprint(1.0)
    False
    """
    h = hashlib.sha256()
    if encoding == "nested":
        _feed_nested(h, parts)
    elif encoding == "flat":
        for p in parts:
            h.update(repr(p).encode() if not isinstance(p, np.ndarray) else p.tobytes())
            h.update(b"\0")
    else:
        raise ValueError(f"unknown fingerprint encoding {encoding!r}; choose from {ENCODINGS}")
    return h.hexdigest()[:FINGERPRINT_DIGITS]


def _feed_nested(h, x) -> None:
    if isinstance(x, np.ndarray):
        a = np.ascontiguousarray(x)
        h.update(f"a{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    elif isinstance(x, dict):
        h.update(b"{")
        for k in sorted(x, key=str):
            _feed_nested(h, str(k))
            _feed_nested(h, x[k])
        h.update(b"}")
    elif isinstance(x, (list, tuple)):
        h.update(f"[{len(x)}".encode())
        for v in x:
            _feed_nested(h, v)
        h.update(b"]")
    else:
        h.update(f"{type(x).__name__}:{x!r};".encode())


__all__ = ["ENCODINGS", "FINGERPRINT_DIGITS", "fingerprint"]
