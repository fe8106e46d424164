"""The printed pattern as a texture: each marker's UVs land on its own printed triangle."""

import numpy as np
import pytest

from clothcap.pattern import new_pattern
from clothcap.pattern.texture import pattern_texture


@pytest.mark.parametrize("template", ["sheet", "pants"])
def test_marker_uvs_land_on_the_markers_printed_colour(template):
    pattern = new_pattern(template, seed=0)
    tex = pattern_texture(pattern)
    assert tex.face_uvs.shape == (pattern.n_markers, 3, 2)
    assert tex.face_uvs.min() >= 0 and tex.face_uvs.max() <= 1
    h, w = tex.image.shape[:2]
    centre = tex.face_uvs.mean(axis=1)
    rows = ((1 - centre[:, 1]) * h).astype(int)
    cols = (centre[:, 0] * w).astype(int)
    printed = tex.image[rows, cols] / 255.0
    assert np.abs(printed - pattern.printed_rgb).max() < 2.5 / 255
    # A wrong v convention (v down) puts the centres on other markers or on white.
    flipped = tex.image[(centre[:, 1] * h).astype(int).clip(0, h - 1), cols] / 255.0
    assert np.mean(np.abs(flipped - pattern.printed_rgb).max(axis=1) < 2.5 / 255) < 0.5
