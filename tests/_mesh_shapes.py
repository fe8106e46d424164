"""Analytic cloth deformations with known ground truth (``clothcap.bench.shapes``)."""

from clothcap.bench.shapes import bend_tube, drape_sheet

__all__ = ["bend_tube", "drape_sheet"]
