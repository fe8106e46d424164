"""The one fingerprint routine gives the values stored captures record (``io.fingerprint``).

The expected digests were computed by the routines it replaced (pipeline.py's and
mesh/windows.py's ``_digest``): a change here makes every stored capture out of date.
"""

from __future__ import annotations

import numpy as np
import pytest

from clothcap.io.fingerprint import fingerprint

A = np.arange(6, dtype=np.float64).reshape(2, 3)


def test_nested_fingerprints_are_the_values_stored_captures_record():
    stages = fingerprint("acquire", "0.1.0", [("cam0", (640, 480), A)], 0.03, {"b": 1, "a": None})
    assert stages == "bbfa6c6ce5757f259ef9ebddf079bb70"
    assert fingerprint(np.arange(4, dtype=np.int64), 7, ("x", 1.5)) == (
        "f6711a003564502c0a41c7a670020a58"
    )


def test_flat_fingerprints_are_the_values_stored_mesh_parts_record():
    parts = fingerprint("mesh-windows-1", "MeshParams()", A, (1, 2), 0.5, encoding="flat")
    assert parts == "ad854dc61b1f8ea07506c04476132789"


def test_fingerprints_tell_types_shapes_and_order_apart():
    assert fingerprint(1) != fingerprint(1.0)
    assert fingerprint(A) != fingerprint(A.reshape(3, 2))
    assert fingerprint([1, 2]) != fingerprint([2, 1])
    assert fingerprint({"a": 1, "b": 2}) == fingerprint({"b": 2, "a": 1})


def test_an_unknown_encoding_is_refused():
    with pytest.raises(ValueError, match="unknown fingerprint encoding"):
        fingerprint(1, encoding="json")
