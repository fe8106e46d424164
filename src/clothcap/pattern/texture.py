"""The printed pattern as a texture, and the UV map that puts it back on the garment.

Every panel's flat layout is a perfect UV map: the print layout (:func:`layout_pattern`)
places each marker triangle at true size on the sheet, so a marker corner's UV is its
position on the printed image. UVs are per face corner (``(M, 3, 2)``): a vertex on a seam
belongs to two panels and so has two UVs, one in each panel's layout.

UV convention: OpenGL's, as USD (``primvars:st``), Alembic, OBJ (``vt``) and Blender use it:
u to the right, v up, (0, 0) the image's bottom-left corner. glTF counts v from the top:
use ``1 - v`` there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from clothcap.pattern.design import Pattern
from clothcap.pattern.printing import INCH_M, PrintLayout, image_size_px, layout_pattern, render_png

__all__ = ["DEFAULT_TEXTURE_DPI", "PatternTexture", "pattern_texture", "texture_uvs"]

#: Texture resolution: a 2 cm marker edge is about 24 pixels, a sheet about 1-2 k pixels wide.
DEFAULT_TEXTURE_DPI = 30.0


@dataclass(frozen=True)
class PatternTexture:
    """The printed pattern as an image and the garment's UVs on it.

    Attributes
    ----------
    image : (h, w, 3) uint8
        sRGB; row 0 is the top of the print.
    face_uvs : (M, 3, 2) float in [0, 1]
        Per face corner (``garment.faces`` order), OpenGL convention (v up from the image's
        bottom row).
    dpi : float, pixels per inch
        Resolution of the image at true size.
    """

    image: np.ndarray
    face_uvs: np.ndarray
    dpi: float


def texture_uvs(layout: PrintLayout, dpi: float) -> np.ndarray:
    """UVs of every marker corner on the layout's image rendered at ``dpi``.

    Parameters
    ----------
    layout : PrintLayout
    dpi : float, pixels per inch of the rendered image (``render_png``)

    Returns
    -------
    (M, 3, 2) float in [0, 1], the corners of ``layout.marker_edges_m`` (the markers' edges,
    before the white gap) over the image's extent in metres, v up.
    """
    w, h = image_size_px(layout, dpi)
    pixel_m = INCH_M / dpi
    return np.asarray(layout.marker_edges_m, dtype=np.float64) / (np.array([w, h]) * pixel_m)


def pattern_texture(pattern: Pattern, dpi: float = DEFAULT_TEXTURE_DPI) -> PatternTexture:
    """The pattern's print as a texture image with the UV of every marker corner.

    Parameters
    ----------
    pattern : Pattern
    dpi : float, pixels per inch of the texture (``DEFAULT_TEXTURE_DPI``)

    Returns
    -------
    PatternTexture

    Examples
    --------
    >>> from clothcap.pattern import new_pattern
    >>> tex = pattern_texture(new_pattern("sheet", seed=0))
    >>> tex.face_uvs.shape[1:], tex.image.dtype
    ((3, 2), dtype('uint8'))
    """
    layout = layout_pattern(pattern)
    return PatternTexture(render_png(layout, dpi), texture_uvs(layout, dpi), float(dpi))
