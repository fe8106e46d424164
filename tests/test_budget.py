"""The information budget reproduces the paper's own numbers (figures 3 and 6, section 6.1,
appendix B)."""

import numpy as np
import pytest

from clothcap.correspond.budget import (
    bits_needed,
    discrete_colour_bits,
    information_budget,
    markers_per_megapixel,
    recovered_percentage,
    strain_bits,
    structural_ambiguity_bits,
)

TRIANGLE_A = structural_ambiguity_bits(3)  # appendix B: three neighbourhood rotations
SCHOLZ_A = structural_ambiguity_bits(4, extra_bits=1.0)  # four directions + oblique views


def test_bits_needed_match_section_6_1_table():
    # cloth drop, pants dance, table cloth, sleeve
    for markers, paper in [(853, 9.7), (3060, 11.6), (4793, 12.2), (13465, 13.7)]:
        assert round(bits_needed(markers), 1) == paper


def test_structural_ambiguity_of_triangles_and_of_scholz_grid():
    # "A = log2 3 = 1.59 bits": log2 3 = 1.58496, which the paper rounds via 1.585.
    assert round(TRIANGLE_A, 3) == 1.585
    assert round(TRIANGLE_A, 1) == 1.6  # figure 6
    assert SCHOLZ_A == 3.0


def test_scholz_five_colours_at_five_percent_error_give_1_93_bits():
    c = discrete_colour_bits(5, 0.05)
    # 1.9355...: the paper quotes 1.93 (truncated to two places).
    assert 1.93 <= c < 1.94
    # "anywhere from 1.65 to 2.04 bits": the 10% end of the range with equal spreading.
    assert round(discrete_colour_bits(5, 0.10), 2) == 1.65
    # Without errors C = log2 5.
    assert discrete_colour_bits(5, 0.0) == pytest.approx(np.log2(5))


def test_figure_6_information_budgets():
    ours = [
        information_budget(3, 5.0, 0.0, round(TRIANGLE_A, 1)),  # 1st iteration
        information_budget(2, 5.0, 7.0, round(TRIANGLE_A, 1)),  # 2nd iteration
        information_budget(0, 5.0, 9.0, 0.0),  # 4th iteration: no neighbours, no ambiguity
    ]
    assert [round(i, 1) for i in ours] == [18.4, 20.4, 14.0]
    # Scholz et al.: I = 9 C - A with 8 neighbours, no strain.
    scholz = information_budget(8, discrete_colour_bits(5, 0.05), 0.0, SCHOLZ_A)
    assert round(scholz, 1) == 14.4
    assert round(information_budget(8, 1.93, 0.0, 3.0), 1) == 14.4


def test_strain_excluding_87_5_percent_adds_3_bits():
    assert strain_bits(0.875) == pytest.approx(3.0)
    assert strain_bits(0.0) == 0.0


def test_markers_per_megapixel_of_figure_3():
    # Pants: 8 cameras at 640x480, 2405.3 recovered markers on average.
    assert round(markers_per_megapixel(2405.3, [(640, 480)] * 8)) == 979
    # Sleeve: 10 cameras at 1500x1000, 7557 recovered markers.
    assert round(markers_per_megapixel(7557, [(1500, 1000)] * 10)) == 504


def test_recovered_percentages_of_section_6_1_table():
    rows = [(819, 853, 96), (2405, 3060, 79), (4361, 4793, 91), (7557, 13465, 56)]
    for recovered, total, paper in rows:
        assert round(recovered_percentage(recovered, total)) == paper


def test_budget_rejects_bad_input():
    with pytest.raises(ValueError):
        bits_needed(0)
    with pytest.raises(ValueError):
        discrete_colour_bits(5, 0.9)
    with pytest.raises(ValueError):
        strain_bits(1.0)
    with pytest.raises(ValueError):
        markers_per_megapixel(10, [])
