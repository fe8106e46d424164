"""A garment pattern: the garment's markers with their random printed colours.

Each marker gets a random colour from the full hue-saturation gamut, subject to every edge
neighbour being dissimilar by at least ``min_neighbour_distance`` in the colour plane
(paper section 3.2). The reference colour is what the cameras measure for the marker; it
starts as the printed colour and is replaced by ``clothcap pattern measure``.

Two palettes: ``uniform`` (the default) draws colours uniformly over the saturation annulus
at full value; ``camera`` is made for real cameras (``camera_marker_colours``): a higher
saturation floor, so no triangle is near the white gaps, and colours spread by
farthest-point sampling in the colour plane (docs/reliability.md, "Real cameras").
"""

from __future__ import annotations

import dataclasses
import inspect
from dataclasses import dataclass

import numpy as np

from clothcap.errors import ClothcapError
from clothcap.pattern.colour import plane_distance, plane_to_rgb, rgb_to_plane
from clothcap.pattern.defaults import MIN_NEIGHBOUR_DISTANCE, PATTERN_SEED
from clothcap.pattern.garment import TEMPLATES, Garment, face_neighbours

#: Default lower bound on colour-plane saturation: near-white markers would vanish into the
#: white gaps printed between triangles.
MIN_SATURATION = 0.3

#: The palettes ``new_pattern`` takes.
PALETTES = ("uniform", "camera")

#: ``camera`` palette: the least colour-plane (linear-light HSV) saturation. At 0.5 the
#: palest channel is half the brightest in linear light (0.73 of it in sRGB), where the
#: uniform palette's 0.3 floor prints pastels whose channels are all within 15% of white.
CAMERA_MIN_SATURATION = 0.5

#: ``camera`` palette: the linear-light HSV value of the printed colours. Full value, as the
#: uniform palette: with a ceiling of 0.8 (every channel darker than the white gaps, headroom
#: for a camera's gain) ``pattern measure`` estimated sigma 0.089 on the drop's JPEG q80
#: footage (0.036 at full value) and acquisition collapsed (recovered 0.99 -> 0.01); at a
#: fixed sigma both recover 0.99 (docs/reliability.md, "Real cameras").
CAMERA_VALUE = 1.0

#: ``camera`` palette: candidate colours drawn per marker for farthest-point sampling.
_CANDIDATES_PER_MARKER = 8


@dataclass(frozen=True)
class Pattern:
    """A printed garment: geometry, neighbours and colours of its M markers.

    Attributes
    ----------
    garment : Garment
        The triangle mesh (faces, panels, flat layout, rest layout).
    params : dict of str to float, metres
        The template's size parameters.
    seed : int
        The seed of the colour draw.
    min_neighbour_distance : float
        Colour-plane distance every edge neighbour pair exceeds.
    neighbours : (M, 3) int
        Marker across each edge of a marker (across seams too), -1 none.
    printed_rgb : (M, 3) float in [0, 1]
        sRGB colour sent to the printer.
    reference_plane : (M, 2) float
        Colour-plane point the cameras see (initially printed).
    colour_sigma : float or None, colour-plane units
        The colour model's noise sigma, estimated by ``pattern measure``.
    """

    garment: Garment
    params: dict
    seed: int
    min_neighbour_distance: float
    neighbours: np.ndarray
    printed_rgb: np.ndarray
    reference_plane: np.ndarray
    colour_sigma: float | None = None

    @property
    def n_markers(self) -> int:
        return self.garment.n_markers

    @property
    def parametric_position(self) -> np.ndarray:
        """(M, 2) float, metres: each marker's centre in its panel's flat layout.

        For a panel sewn to itself (``garment.panel_period_m > 0``) the first coordinate is
        periodic and is returned in [0, period).
        """
        centre = self.garment.face_uv.mean(axis=1)
        period = self.garment.panel_period_m[self.garment.face_panel]
        wrapped = np.where(
            period > 0, np.mod(centre[:, 0], np.where(period > 0, period, 1)), centre[:, 0]
        )
        return np.stack([wrapped, centre[:, 1]], axis=1)

    @property
    def printed_plane(self) -> np.ndarray:
        """(M, 2) float: colour-plane points of the printed colours."""
        return rgb_to_plane(self.printed_rgb)

    def rest_marker_centres(self) -> np.ndarray:
        """(M, 3) float, metres: marker centres in the garment's 3D rest layout."""
        return self.garment.rest_vertices[self.garment.faces].mean(axis=1)

    def with_reference(self, reference_plane: np.ndarray, colour_sigma: float) -> Pattern:
        """A copy with measured reference colours and colour-model sigma."""
        reference_plane = np.asarray(reference_plane, dtype=np.float64)
        if reference_plane.shape != (self.n_markers, 2):
            raise ValueError(f"reference_plane must be ({self.n_markers}, 2)")
        return dataclasses.replace(
            self, reference_plane=reference_plane, colour_sigma=float(colour_sigma)
        )


def quantise_rgb(rgb: np.ndarray) -> np.ndarray:
    """Round colours in [0, 1] to the 8-bit values a print file holds.

    Parameters
    ----------
    rgb : array_like of float in [0, 1]
        Colours, any shape.

    Returns
    -------
    ndarray of float in [0, 1]
        Multiples of 1/255, same shape.
    """
    return np.round(np.asarray(rgb) * 255.0) / 255.0


def random_marker_colours(
    neighbours: np.ndarray,
    min_neighbour_distance: float,
    seed: int,
    min_saturation: float = MIN_SATURATION,
    max_rounds: int = 10_000,
) -> np.ndarray:
    """Random colour-plane points, uniform over the saturation annulus, with neighbours apart.

    Draws every colour at once, then redraws one end of every too-similar edge until none is
    left (a randomised colouring; converges in a few rounds for distances up to ~0.5). Colours
    pass through 8-bit sRGB, so the distance holds for the printed colours.

    Parameters
    ----------
    neighbours : (M, 3) int
        Edge neighbours (-1 for none).
    min_neighbour_distance : float
        Required colour-plane distance between edge neighbours, in [0, 1.2).
    seed : int
        Seed of the draw.
    min_saturation : float
        Inner radius of the annulus (HSV saturation).
    max_rounds : int
        Most rounds of redrawing.

    Returns
    -------
    (M, 2) float
        Colour-plane points.

    Raises
    ------
    ClothcapError
        When the distance is outside [0, 1.2), or no colouring is found in ``max_rounds``.
    """
    _check_distance(min_neighbour_distance)
    rng = np.random.default_rng(seed)
    m = len(neighbours)

    def draw(k: int) -> np.ndarray:
        # Uniform in area over the annulus min_saturation <= s <= 1.
        s = np.sqrt(rng.uniform(min_saturation**2, 1.0, k))
        h = rng.uniform(0, 2 * np.pi, k)
        # Through 8-bit sRGB and back, so the guarantee holds for the printed colours.
        return rgb_to_plane(quantise_rgb(plane_to_rgb(np.stack([s * np.cos(h), s * np.sin(h)], 1))))

    colours = draw(m)
    a, b = _neighbour_pairs(neighbours)
    for _ in range(max_rounds):
        bad = plane_distance(colours[a], colours[b]) < min_neighbour_distance
        if not bad.any():
            return colours
        redo = np.unique(np.where(rng.random(bad.sum()) < 0.5, a[bad], b[bad]))
        colours[redo] = draw(len(redo))
    raise _uncolourable(min_neighbour_distance)


def _neighbour_pairs(neighbours: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each pair of neighbouring markers once: (a, b) with a < b."""
    a = np.repeat(np.arange(len(neighbours)), neighbours.shape[1])
    b = neighbours.reshape(-1)
    keep = b > a
    return a[keep], b[keep]


def _uncolourable(min_neighbour_distance: float) -> ClothcapError:
    return ClothcapError(
        f"could not colour the pattern with neighbour distance {min_neighbour_distance}: "
        "choose a smaller distance"
    )


def _check_distance(min_neighbour_distance: float) -> None:
    if not 0 <= min_neighbour_distance < 1.2:
        raise ClothcapError(
            f"min neighbour colour distance {min_neighbour_distance} is outside [0, 1.2): "
            "the colour plane is a unit disk and each marker has three neighbours"
        )


def _farthest_points(candidates: np.ndarray, k: int, first: int) -> np.ndarray:
    """Indices of ``k`` of ``candidates`` (C, 2) by greedy farthest-point sampling."""
    chosen = np.empty(k, dtype=np.int64)
    chosen[0] = first
    nearest = plane_distance(candidates, candidates[first])
    for i in range(1, k):
        chosen[i] = int(np.argmax(nearest))
        np.minimum(nearest, plane_distance(candidates, candidates[chosen[i]]), out=nearest)
    return chosen


def camera_marker_colours(
    neighbours: np.ndarray,
    min_neighbour_distance: float,
    seed: int,
    min_saturation: float = CAMERA_MIN_SATURATION,
    value: float = CAMERA_VALUE,
    max_rounds: int = 10_000,
) -> np.ndarray:
    """Colour-plane points for real cameras: saturated, spread apart, neighbours apart.

    Draws ``8 M`` candidates uniformly over the annulus ``min_saturation <= s <= 1`` (through
    8-bit sRGB at linear value ``value``, as printed), keeps ``M`` of them by farthest-point
    sampling in the colour plane (the colour model's space: no two markers' colours are
    closer than they must be), deals them to the markers at random, then swaps one end of
    every too-similar edge with a random marker's colour until no edge is left.

    Parameters
    ----------
    neighbours : (M, 3) int
        Edge neighbours (-1 for none).
    min_neighbour_distance : float
        Required colour-plane distance between edge neighbours, in [0, 1.2).
    seed : int
        Seed of the draw.
    min_saturation : float
        Least HSV saturation of the linear-light colour, in [0, 1).
    value : float
        Linear-light HSV value of the printed colours, in (0, 1].
    max_rounds : int
        Most rounds of swapping.

    Returns
    -------
    (M, 2) float
        Colour-plane points; printed as ``plane_to_rgb(points, value)`` in 8-bit sRGB.

    Raises
    ------
    ClothcapError
        When the distance is outside [0, 1.2), or no colouring is found in ``max_rounds``.
    """
    _check_distance(min_neighbour_distance)
    rng = np.random.default_rng(seed)
    m = len(neighbours)
    c = max(_CANDIDATES_PER_MARKER * m, 64)
    s = np.sqrt(rng.uniform(min_saturation**2, 1.0, c))
    h = rng.uniform(0, 2 * np.pi, c)
    printed = quantise_rgb(plane_to_rgb(np.stack([s * np.cos(h), s * np.sin(h)], 1), value))
    candidates = rgb_to_plane(printed)
    colours = candidates[_farthest_points(candidates, m, int(rng.integers(c)))]
    colours = colours[rng.permutation(m)]
    a, b = _neighbour_pairs(neighbours)
    for _ in range(max_rounds):
        bad = plane_distance(colours[a], colours[b]) < min_neighbour_distance
        if not bad.any():
            return colours
        # One end of each bad edge trades colours with a random marker (the set is kept).
        redo = np.unique(np.where(rng.random(bad.sum()) < 0.5, a[bad], b[bad]))
        for i, j in zip(redo, rng.integers(0, m, len(redo)), strict=True):
            colours[[i, j]] = colours[[j, i]]
    raise _uncolourable(min_neighbour_distance)


def new_pattern(
    template: str,
    seed: int = PATTERN_SEED,
    min_neighbour_distance: float = MIN_NEIGHBOUR_DISTANCE,
    marker_edge_m: float | None = None,
    palette: str = "uniform",
    **size_m: float,
) -> Pattern:
    """Make a garment pattern from a template with random marker colours.

    Parameters
    ----------
    template : str
        ``sheet`` (width_m, height_m), ``tube`` (circumference_m, length_m) or ``pants``
        (leg_circumference_m, leg_length_m, waist_height_m).
    seed : int
        Seed of the colour draw; the same seed gives the identical pattern.
    min_neighbour_distance : float
        Colour-plane distance between edge neighbours.
    marker_edge_m : float, metres, optional
        Triangle edge (template default if None).
    palette : {"uniform", "camera"}
        ``uniform``: colours uniform over saturation 0.3-1 at full value
        (``random_marker_colours``); ``camera``: saturation 0.5-1 at full value, spread by
        farthest-point sampling (``camera_marker_colours``).
    **size_m : float, metres
        The template's sizes; the others take the template's defaults.

    Returns
    -------
    Pattern
        The garment, its sizes (defaults included), seed and printed and reference colours.

    Raises
    ------
    ClothcapError
        For an unknown template or palette, a size it does not take or cannot make, or a
        neighbour distance that cannot be met.

    Examples
    --------
    >>> pattern = new_pattern("sheet", seed=1, width_m=0.3, height_m=0.3)
    >>> pattern.garment.template
    'sheet'
    """
    if template not in TEMPLATES:
        raise ClothcapError(
            f"unknown garment template {template!r}; choose from {sorted(TEMPLATES)}"
        )
    if palette not in PALETTES:
        raise ClothcapError(f"unknown palette {palette!r}; choose from {list(PALETTES)}")
    kwargs = dict(size_m)
    if marker_edge_m is not None:
        kwargs["marker_edge_m"] = marker_edge_m
    try:
        garment = TEMPLATES[template](**kwargs)
    except TypeError as exc:
        raise ClothcapError(f"bad size parameter for template {template!r}: {exc}") from None
    neighbours = face_neighbours(garment.faces)
    if palette == "camera":
        plane = camera_marker_colours(neighbours, min_neighbour_distance, seed)
        rgb = quantise_rgb(plane_to_rgb(plane, CAMERA_VALUE))
    else:
        plane = random_marker_colours(neighbours, min_neighbour_distance, seed)
        rgb = quantise_rgb(plane_to_rgb(plane))
    # Record every size, defaults included, so the file says what was made.
    defaults = {
        name: par.default
        for name, par in inspect.signature(TEMPLATES[template]).parameters.items()
        if name != "marker_edge_m"
    }
    params = {k: float(kwargs.get(k, v)) for k, v in defaults.items()}
    return Pattern(
        garment=garment,
        params=params,
        seed=int(seed),
        min_neighbour_distance=float(min_neighbour_distance),
        neighbours=neighbours,
        printed_rgb=rgb,
        reference_plane=rgb_to_plane(rgb),
    )
