"""Marker detection: uniformly coloured blobs in the luminance-free colour plane (appendix A).

Every pixel is mapped to the colour plane (HSV with V dropped, ``(s cos h, s sin h)``);
unsaturated pixels (the white gaps printed between triangles, grey background) and very dark
ones are not marker pixels, and pixels whose 3x3 mean colour is unsaturated (a grey floor's
noise) seed no region (``DetectParams.seed_saturation_floor``, not in the paper). Blobs are
found in two stages, repeated over increasing pixel distance thresholds (the paper's affinity
thresholds) on the pixels no earlier pass explained:

1. *Region growing on pixel similarity*: 4-neighbouring pixels join when their colour-plane
   distance is below the pass's threshold. This is sensitive to noise and leaks across
   smoothed colour boundaries, so its regions only seed stage 2.
2. *Regrowing from the mean colour*: each seed's mean colour is computed and the seed grows
   (up to ``regrow_radius_px``) over the pixels close to that colour; the blob must contain
   the seed's centre of mass. Closeness is measured across the ray from white through the
   mean colour, since blur blends a marker with the white gap along that ray, and a blob pixel
   must be at least ``blob_coverage`` marker (so the blob outlines the printed triangle); the
   blurred rim left outside is explained by the blob and not searched again.

The first pass is the strictest; later, looser passes pick up markers whose every pixel
differs from its neighbours by more (small, strongly saturated or noisy markers). Blobs
outside ``[min_area, max_area]`` pixels, and blobs cut by the image border, are rejected.
A last pass, not in the paper (``DetectParams.small_min_area``), finds markers under about
7 pixels across from single-pixel seeds and keeps those of its blobs that are not fragments
of markers already found.
Per blob: sub-pixel centre (centroid), mean colour (of its core), covariance (the fitted
ellipse) and area.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import cv2
import numpy as np
from scipy.spatial import cKDTree

from clothcap.detect.blur import MotionBlur
from clothcap.errors import ClothcapError
from clothcap.pattern.colour import srgb_to_linear


@dataclass(frozen=True)
class DetectParams:
    """Settings of marker detection and image-neighbour linking.

    Attributes
    ----------
    pixel_distances : tuple of float
        Increasing colour-plane distances below which 4-neighbouring pixels join a stage-1
        region, one detection pass each.
    saturation_floor : float
        Pixels of lower colour-plane saturation are not marker pixels.
    value_floor : float in [0, 1]
        Pixels of lower HSV value (too dark for a hue) are not marker pixels.
    min_seed_area : int, pixels
        Smaller stage-1 regions seed nothing.
    seed_saturation_floor : float
        Pixels whose mean colour over their 3x3 neighbourhood is less saturated seed no stage-1
        region (not in the paper; 0 disables): a grey floor's noise lifts single pixels above
        ``saturation_floor``, but its 3x3 mean is the floor's tint (about 0.1), while printed
        colours are at least 0.3 saturated.
    regrow_distance : float
        Colour-plane distance of a blob pixel from the ray through its seed's mean colour (and
        between the mean colours of two touching blobs).
    blob_coverage : float in (0, 1]
        A blob pixel's colour lies within ``1 - blob_coverage`` of its blob's mean colour along
        the mean colour's ray.
    regrow_radius_px : float, pixels
        How far beyond its seed a blob may regrow.
    min_area, max_area : int, pixels
        Blob size limits.
    small_min_area : int or None, pixels
        A last pass (not in the paper; None skips it) over the pixels no earlier pass explained,
        at ``small_pixel_distance``, in which a single pixel (also any local maximum of
        saturation) seeds a region and blobs down to this size (or ``min_area`` if less) count:
        small or steeply turned markers, whose every pixel touches a blurred edge, leave no
        larger seeds. A blob of this pass is a fragment of an earlier blob, not a marker, when
        its centre lies within ``fragment_sigma`` of it in the earlier blob's ellipse metric
        (inside that marker), or within ``fragment_sigma_same_colour`` and of its colour or a
        blend of it with the gap and a neighbour (printed neighbours differ in colour).
    small_pixel_distance : float
        The small-marker pass's stage-1 pixel distance.
    small_saturation_floor : float
        The small-marker pass's blobs are at least this saturated (printed colours are; the
        blotches of a tinted background or floor just above ``saturation_floor`` are not).
    fragment_sigma, fragment_sigma_same_colour : float
        Mahalanobis distances (ellipse standard deviations; the centres of adjacent markers are
        about 2.8 apart).
    link_candidates : int
        Nearest markers (in pixels) examined per marker when voting.
    link_votes : int
        Links each marker votes for (the paper's three closest).
    ellipse_ratio : float >= 1
        Largest axis-length ratio between two ellipses still similar.
    max_link_sigma : float
        Largest link length in the voting marker's ellipse metric (Mahalanobis distance, ellipse
        standard deviations).
    min_link_colour_distance : float
        Linked markers closer in colour conflict with the printed pattern (printed neighbours
        are dissimilar); 0 disables.
    link_samples : int
        Pixels sampled along a link for the colour check; 0 disables.
    link_colour_tolerance : float
        Colour-plane distance a sampled pixel may lie from the blends of the white gap with the
        two markers' colours.
    white_balance : bool
        ``detect_frame`` first makes the image's white gaps neutral (``clothcap.detect.white``;
        not in the paper): colours of cameras of different gain and white balance, and of the
        flat shots and the scene, compared in one space.
    denoise_px : int or None
        Diameter of the edge-preserving (bilateral) filter ``detect_frame`` applies before
        detection (not in the paper; 0 disables; None: the stages choose,
        ``COMPRESSED_DENOISE_PX`` for JPEG footage and 0 for video and lossless, see
        ``clothcap.stages.acquire.footage_detect_params``): JPEG blocks and ringing break a
        marker's pixels apart in the colour plane, and the filter smooths them within a
        marker but not across its edges. On the tiny capture as JPEG q80 4:2:0: recovered
        0.89 -> 0.96 of visible markers, mislabelled 1.8% -> 0.5%; on lossless footage it
        costs (studio sleeve: measured sigma 0.012 -> 0.022), and on H.264's deblocked frames
        (real-camera drop at the wide framing: 0.960 recovered unfiltered, 0.909 filtered).
    denoise_levels : float
        The filter's colour sigma, in 8-bit levels.
    luma_cells : bool or None
        ``detect_frame`` first finds the markers as the cells that the printed gaps' luma
        ridges enclose (``clothcap.detect.luma``; not in the paper), then the colour-plane
        passes above find the rest. None: the stages choose (on for JPEG footage, whose
        half-resolution chroma smears small markers; ``footage_detect_params``); off when
        called directly.
    luma_ridge : float
        Smaller eigenvalue of the luma Hessian (luma in [0, 1], per pixel squared) below whose
        negative a pixel is a gap pixel.
    luma_sigma_px : float
        Luma smoothing before the Hessian, pixels.
    luma_min_area : int
        Smallest cell, pixels.
    luma_saturation_floor : float
        A cell's mean colour is at least this saturated (grey floor, white cloth: no marker).
    luma_merge_distance : float
        Cells meeting across a ridge whose mean colours are closer in the colour plane are one
        marker (0: no merging); printed neighbours differ by more (``regrow_distance``).
    unmix_sigma_px : float or None
        When positive, every marker's colour is solved for jointly from the image's chroma
        modelled as its markers' masks blurred by a Gaussian of this many pixels
        (``clothcap.detect.luma.unmix_colours``; not in the paper) instead of averaged over
        the blob's core. None: the stages choose (JPEG footage: ``COMPRESSED_UNMIX_PX``);
        0 when called directly.
    """

    pixel_distances: tuple[float, ...] = (0.05, 0.12, 0.3)
    saturation_floor: float = 0.12
    value_floor: float = 0.25
    min_seed_area: int = 3
    seed_saturation_floor: float = 0.16
    regrow_distance: float = 0.12
    blob_coverage: float = 0.6
    regrow_radius_px: float = 12.0
    min_area: int = 20
    max_area: int = 1500
    small_min_area: int | None = 6
    small_pixel_distance: float = 0.3
    small_saturation_floor: float = 0.25
    fragment_sigma: float = 2.0
    fragment_sigma_same_colour: float = 4.0
    link_candidates: int = 10
    link_votes: int = 3
    ellipse_ratio: float = 2.0
    max_link_sigma: float = 5.5
    min_link_colour_distance: float = 0.15
    link_samples: int = 9
    link_colour_tolerance: float = 0.2
    white_balance: bool = True
    denoise_px: int | None = None
    denoise_levels: float = 50.0
    luma_cells: bool | None = None
    luma_ridge: float = 0.004
    luma_sigma_px: float = 0.8
    luma_min_area: int = 6
    luma_saturation_floor: float = 0.2
    luma_merge_distance: float = 0.12
    unmix_sigma_px: float | None = None

    def __post_init__(self) -> None:
        d = tuple(float(x) for x in np.atleast_1d(self.pixel_distances))
        if not d or any(not 0 < x <= 2 for x in d) or list(d) != sorted(d):
            raise ClothcapError(
                f"pixel distances must be increasing values in (0, 2], got {self.pixel_distances}"
            )
        object.__setattr__(self, "pixel_distances", d)
        positive = (
            "regrow_distance",
            "regrow_radius_px",
            "max_link_sigma",
            "fragment_sigma",
            "fragment_sigma_same_colour",
        )
        for name in positive:
            if not getattr(self, name) > 0:
                raise ClothcapError(f"detect parameter {name} must be positive")
        if not 0 < self.blob_coverage <= 1:
            raise ClothcapError(f"blob_coverage must be in (0, 1], got {self.blob_coverage}")
        if not 1 <= self.min_area <= self.max_area:
            raise ClothcapError(
                f"blob area limits must satisfy 1 <= min_area <= max_area, "
                f"got {self.min_area}, {self.max_area}"
            )
        if not self.ellipse_ratio >= 1:
            raise ClothcapError(f"ellipse_ratio must be >= 1, got {self.ellipse_ratio}")
        if self.small_min_area is not None and self.small_min_area < 1:
            raise ClothcapError(f"small_min_area must be >= 1 or None, got {self.small_min_area}")
        for name in ("link_candidates", "link_votes", "min_seed_area"):
            if getattr(self, name) < 1:
                raise ClothcapError(f"detect parameter {name} must be at least 1")
        for name in (
            "saturation_floor",
            "seed_saturation_floor",
            "value_floor",
            "min_link_colour_distance",
            "small_saturation_floor",
        ):
            if not 0 <= getattr(self, name) <= 2:
                raise ClothcapError(f"detect parameter {name} must be in [0, 2]")
        if (self.denoise_px is not None and self.denoise_px < 0) or not self.denoise_levels > 0:
            raise ClothcapError("denoise_px must be >= 0 and denoise_levels positive")
        if not (self.luma_ridge > 0 and self.luma_sigma_px > 0 and self.luma_min_area >= 1):
            raise ClothcapError("luma_ridge and luma_sigma_px must be positive, luma_min_area >= 1")
        if self.unmix_sigma_px is not None and not self.unmix_sigma_px >= 0:
            raise ClothcapError(f"unmix_sigma_px must be >= 0, got {self.unmix_sigma_px}")
        if self.link_samples < 0 or self.link_colour_tolerance < 0:
            raise ClothcapError("link_samples and link_colour_tolerance must be non-negative")

    def as_dict(self) -> dict:
        """The settings as plain values (for provenance records)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


#: The denoising filter's diameter, pixels, for compressed footage (``denoise_px`` None).
COMPRESSED_DENOISE_PX = 5
#: The chroma mixing blur unmixed on JPEG footage (``unmix_sigma_px`` None), pixels. On the
#: wide real-camera drop as JPEG q80 (6 frames x 3 cameras), colour error median of the
#: detections against the reference colours: core mean 0.146, unmixed at 0.5 px 0.109, 0.65
#: 0.106, 0.8 0.113, 1.2 0.143, 1.6 0.178 (wider blurs over-correct with ellipse masks; with
#: the true masks 1.4 px is best, 0.075).
COMPRESSED_UNMIX_PX = 0.65

#: The default settings (a module-level instance, so defaults are not rebuilt per call).
DEFAULT_PARAMS = DetectParams()


@dataclass(frozen=True)
class ImageMarkers:
    """The markers detected in one image.

    Attributes
    ----------
    centres : (n, 2) float, pixels
        Sub-pixel blob centres in the distorted image, pixel (0, 0) the centre of the top-left
        pixel.
    colours : (n, 2) float
        Mean colour of each blob's core (its pixels more saturated than the blob's mean) as a
        colour-plane point.
    ellipses : (n, 2, 2) float, pixels^2
        Covariance of each blob (its fitted ellipse).
    areas : (n,) int, pixels
        Each blob's size.
    links : (k, 2) int
        Image-neighbour links ``i < j`` kept after voting and colour check.
    blur : MotionBlur or None
        The image's motion blur (``clothcap.detect.blur``; ``detect_frame`` measures it),
        None when not measured.
    """

    centres: np.ndarray
    colours: np.ndarray
    ellipses: np.ndarray
    areas: np.ndarray
    links: np.ndarray
    blur: MotionBlur | None = None

    def __post_init__(self) -> None:
        n = len(self.centres)
        shapes = {
            "centres": (self.centres, (n, 2)),
            "colours": (self.colours, (n, 2)),
            "ellipses": (self.ellipses, (n, 2, 2)),
            "areas": (self.areas, (n,)),
        }
        for name, (arr, shape) in shapes.items():
            if np.shape(arr) != shape:
                raise ValueError(
                    f"ImageMarkers.{name} must have shape {shape}, got {np.shape(arr)}"
                )
        links = np.asarray(self.links)
        if links.ndim != 2 or links.shape[1] != 2:
            raise ValueError(f"ImageMarkers.links must have shape (k, 2), got {links.shape}")
        bad = len(links) and (links.min() < 0 or links.max() >= n)
        if bad or np.any(links[:, 0] >= links[:, 1]):
            raise ValueError("ImageMarkers.links must hold marker indices i < j")

    @property
    def n_markers(self) -> int:
        return int(len(self.centres))


def empty_links() -> np.ndarray:
    """(0, 2) int: no links."""
    return np.zeros((0, 2), dtype=np.int64)


def detect_markers(image_rgb: np.ndarray, *, params: DetectParams = DEFAULT_PARAMS) -> ImageMarkers:
    """Detect the colour markers of one image (blobs only; ``links`` is empty).

    Parameters
    ----------
    image_rgb : (h, w, 3) uint8
        The image, sRGB.
    params : DetectParams
        The detector's settings.

    Returns
    -------
    ImageMarkers
        Blobs in detection order (pass by pass).
    """
    return _detect(colour_plane(image_rgb), params)


#: sRGB decoding of every 8-bit value (IEC 61966-2-1), as a lookup table.
_SRGB_TO_LINEAR = srgb_to_linear(np.arange(256) / 255.0).astype(np.float32)


def colour_plane(image_rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The image in the colour plane, and its HSV value.

    The same mapping as ``clothcap.pattern.colour.rgb_to_plane``, in float32 through OpenCV
    (a quarter of its time on a 640x480 image).

    Parameters
    ----------
    image_rgb : (h, w, 3) uint8
        The image, sRGB.

    Returns
    -------
    x, y : (h, w) float32
        Colour-plane coordinates ``(s cos h, s sin h)``.
    value : (h, w) float32
        HSV value in [0, 1].
    """
    image_rgb = np.asarray(image_rgb)
    if image_rgb.ndim == 2 or (image_rgb.ndim == 3 and image_rgb.shape[2] == 1):
        raise ValueError(
            f"image is greyscale ({image_rgb.shape}); detection needs colour, (h, w, 3) uint8 RGB"
        )
    if image_rgb.ndim != 3 or image_rgb.shape[2] != 3 or image_rgb.dtype != np.uint8:
        raise ValueError(
            f"image must be (h, w, 3) uint8 RGB, got {image_rgb.shape} {image_rgb.dtype}"
        )
    # Hue and saturation of linear light (clothcap.pattern.colour); value stays the encoded
    # sRGB brightness, which the detection thresholds are stated in.
    # (OpenCV's per-channel max and float lookup table: a tenth of NumPy's max over axis 2
    # and a fifth of its fancy indexing.)
    image_rgb = np.ascontiguousarray(image_rgb)
    r, g, b = cv2.split(image_rgb)
    value = cv2.max(cv2.max(r, g), b).astype(np.float32)
    value *= np.float32(1 / 255)
    linear = cv2.LUT(image_rgb, _SRGB_TO_LINEAR)
    hue, sat, _ = cv2.split(cv2.cvtColor(linear, cv2.COLOR_RGB2HSV))
    x, y = cv2.polarToCart(sat, hue, angleInDegrees=True)
    return x, y, value


def _max_neighbour_distance(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(h, w) float32: largest colour-plane distance from each pixel to a 4-neighbour.

    Stage 1 joins pixels across edges shorter than a threshold; cutting every pixel that has a
    longer incident edge turns that into one binary connected-components call (it cuts a line
    of pixels rather than of edges; stage 2 regrows what the cut removed).
    """
    horiz = cv2.magnitude(x[:, 1:] - x[:, :-1], y[:, 1:] - y[:, :-1])
    vert = cv2.magnitude(x[1:] - x[:-1], y[1:] - y[:-1])
    out = np.zeros_like(x)
    np.maximum(out[:, 1:], horiz, out=out[:, 1:])
    np.maximum(out[:, :-1], horiz, out=out[:, :-1])
    np.maximum(out[1:], vert, out=out[1:])
    np.maximum(out[:-1], vert, out=out[:-1])
    return out


def _detect(plane: tuple[np.ndarray, np.ndarray, np.ndarray], params: DetectParams) -> ImageMarkers:
    x, y, value = plane
    sat = x * x + y * y  # squared saturation
    marker_px = (sat >= params.saturation_floor**2) & (value >= params.value_floor)
    # A grey floor's noise lifts single pixels over saturation_floor, and in the looser passes
    # they would seed tens of thousands of regions; averaged over 3x3 pixels it is the floor's
    # own tint. Seeds are taken where that average is colourful.
    mean_x, mean_y = cv2.blur(x, (3, 3)), cv2.blur(y, (3, 3))
    floor = np.float32(params.seed_saturation_floor) ** 2
    seedable = marker_px & (mean_x * mean_x + mean_y * mean_y >= floor)
    gradient = _max_neighbour_distance(x, y)
    claimed = np.zeros(x.shape, dtype=bool)
    found = []
    passes = [(d, params.min_seed_area, params.min_area) for d in params.pixel_distances]
    if params.small_min_area is not None:
        small = min(params.small_min_area, params.min_area)
        passes.append((params.small_pixel_distance, 1, small))
    for k, (max_step, min_seed_area, min_area) in enumerate(passes):
        free = marker_px & ~claimed
        seeds = free & seedable & (gradient < max_step)
        if k == len(params.pixel_distances):
            # Small markers: every pixel of a few-pixel triangle touches a blurred edge, and
            # the blended gap pixels around it join it to its neighbours; its most saturated
            # pixel (a local maximum of saturation) seeds it instead.
            seeds |= free & seedable & (sat >= cv2.dilate(np.where(free, sat, 0), _SQUARE))
        blobs = _one_pass(x, y, free, seeds, params, min_seed_area, min_area)
        if blobs is not None:
            claimed.reshape(-1)[blobs[0]] = True
            if blobs[1] is not None:
                new = blobs[1]
                if k == len(params.pixel_distances):
                    blob_sat = (new[1] ** 2).sum(axis=1)
                    new = tuple(v[blob_sat >= params.small_saturation_floor**2] for v in new)
                if k == len(params.pixel_distances) and found:
                    new = _drop_fragments(new, found, params)
                found.append(new)
    if not found:
        return ImageMarkers(
            np.zeros((0, 2)),
            np.zeros((0, 2)),
            np.zeros((0, 2, 2)),
            np.zeros(0, np.int64),
            empty_links(),
        )
    centres, colours, ellipses, areas = (np.concatenate(v) for v in zip(*found, strict=True))
    return ImageMarkers(centres, colours, ellipses, areas, empty_links())


def _drop_fragments(new, found, params):
    """The blobs of ``new`` (centres, colours, ellipses, areas) that are not fragments of a
    blob in ``found``: centre within ``fragment_sigma`` of an earlier blob (its ellipse
    metric), or within ``fragment_sigma_same_colour`` of one and of its colour or a blend of
    it with the gap, or within that of two and a blend of both (between touching markers)."""
    centres, colours, ellipses, _ = (np.concatenate(v) for v in zip(*found, strict=True))
    inv = np.linalg.inv(ellipses)
    # Candidate pairs within the largest ellipse's reach, then the exact test per pair.
    far = max(params.fragment_sigma, params.fragment_sigma_same_colour)
    reach = far * float(np.sqrt(np.linalg.eigvalsh(ellipses)[:, 1].max()))
    pairs = cKDTree(new[0]).sparse_distance_matrix(cKDTree(centres), reach, output_type="ndarray")
    i, j = pairs["i"], pairs["j"]
    d = new[0][i] - centres[j]
    maha2 = np.einsum("pa,pab,pb->p", d, inv[j], d)
    # Its colour, or a blend of it with the white gap and a neighbour (the blurred rim): within
    # regrow_distance across the ray from white through the earlier blob's colour, or less
    # than half as saturated.
    mean, col = colours[j], new[1][i]
    mean2 = np.maximum((mean * mean).sum(axis=1), 1e-12)
    along = (col * mean).sum(axis=1) / mean2
    across2 = ((col - along[:, None] * mean) ** 2).sum(axis=1)
    same = (across2 < params.regrow_distance**2) & (along > 0) & (along < 1 + params.blob_coverage)
    same |= (col * col).sum(axis=1) < 0.25 * mean2
    frag = np.zeros(len(new[0]), dtype=bool)
    inside = maha2 < params.fragment_sigma**2
    near = maha2 < params.fragment_sigma_same_colour**2
    frag[i[inside | (same & near)]] = True
    # Between two touching markers: a blend of both (and the gap), near each of them.
    i, j = i[near], j[near]
    order = np.argsort(i, kind="stable")
    i, j = i[order], j[order]
    pair = np.flatnonzero(i[1:] == i[:-1])  # consecutive near blobs of one small blob
    if len(pair):
        q = i[pair]
        d = _distance_to_triangle(new[1][q], colours[j[pair]], colours[j[pair + 1]])
        frag[q[d < params.regrow_distance]] = True
    return tuple(v[~frag] for v in new)


def _distance_to_triangle(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n,) distances of colour-plane points p to the triangles (white = origin, a, b)."""

    def to_segment(u, v):
        e = v - u
        t = np.clip(((p - u) * e).sum(1) / np.maximum((e * e).sum(1), 1e-12), 0.0, 1.0)
        return np.linalg.norm(p - u - t[:, None] * e, axis=1)

    zero = np.zeros_like(p)
    d = np.minimum(np.minimum(to_segment(zero, a), to_segment(zero, b)), to_segment(a, b))

    # Inside: the point is on the same side of all three edges.
    def cross(u, v, w):
        return (v[:, 0] - u[:, 0]) * (w[:, 1] - u[:, 1]) - (v[:, 1] - u[:, 1]) * (w[:, 0] - u[:, 0])

    s1, s2, s3 = cross(zero, a, p), cross(a, b, p), cross(b, zero, p)
    inside = ((s1 >= 0) & (s2 >= 0) & (s3 >= 0)) | ((s1 <= 0) & (s2 <= 0) & (s3 <= 0))
    return np.where(inside, 0.0, d)


_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
_SQUARE = np.ones((3, 3), np.uint8)


def _nonzero(mask: np.ndarray) -> np.ndarray:
    """Flat indices of the nonzero pixels of a (h, w) bool or uint8 mask, in raster order."""
    found = cv2.findNonZero(mask.view(np.uint8))  # a third of np.flatnonzero's time
    if found is None:
        return np.zeros(0, dtype=np.intp)
    found = found.reshape(-1, 2).astype(np.intp)
    return found[:, 1] * mask.shape[1] + found[:, 0]


#: Pixel steps (dx, dy) to the 4-neighbours, and to the 8-neighbours.
_CROSS_STEPS = (np.array([1, -1, 0, 0]), np.array([0, 0, 1, -1]))
_SQUARE_STEPS = (np.array([1, -1, 0, 0, 1, -1, 1, -1]), np.array([0, 0, 1, -1, 1, 1, -1, -1]))


def _sparse_front(pixels, owners, untested_flat, w: int, square: bool):
    """The untested 4- (or 8-) neighbours of ``pixels`` and the largest owner reaching each.

    The same as one dilation step of the owner image, restricted to the neighbours of a few
    pixels (the regrowing front once most blobs have stopped growing).
    """
    n = len(untested_flat)
    dx, dy = _SQUARE_STEPS if square else _CROSS_STEPS
    # All directions at once: (steps, pixels) arrays.
    column = pixels % w + dx[:, None]
    target = pixels + (dy * w + dx)[:, None]
    ok = (column >= 0) & (column < w) & (target >= 0) & (target < n)
    ok[ok] = untested_flat[target[ok]]
    front = target[ok]
    reached = np.broadcast_to(owners, target.shape)[ok].astype(np.intp)
    # By pixel, then largest owner first (owners are seed labels, fewer than n); sorting the
    # packed keys is a third of the time of an argsort and its two gathers.
    key = np.sort(front * n + (n - 1 - reached))
    front, reached = np.divmod(key, n)
    reached = n - 1 - reached
    first = np.ones(len(front), dtype=bool)
    first[1:] = front[1:] != front[:-1]
    return front[first], reached[first]


def _close_to_mean(xf, yf, pixels, owners, mean_x, mean_y, params):
    """(near, rim) bool per pixel: in its owner's blob; a blend of its owner with the gap.

    Blurred into the white gap, a marker's colour desaturates along the ray from the origin
    through it: the distance to the mean colour is measured across that ray (the hue change
    the gap does not explain), and along it a blob pixel must lie within ``1 - blob_coverage``
    of the mean: at least that much marker, and not a neighbour of the same hue printed
    more or less saturated.
    """
    px, py = xf[pixels], yf[pixels]
    mx, my = mean_x[owners], mean_y[owners]
    along = (px * mx + py * my) / np.maximum(mx * mx + my * my, 1e-12)
    rim = (px - along * mx) ** 2 + (py - along * my) ** 2 < params.regrow_distance**2
    return rim & (np.abs(along - 1) <= 1 - params.blob_coverage), rim


def _one_pass(x, y, free, seeds, params, min_seed_area: int, min_area: int):
    """One detection pass: stage-1 regions (at least ``min_seed_area`` pixels) as seeds,
    stage-2 regrowing, size threshold (``min_area`` to ``params.max_area``).

    Returns (flat indices of the pixels the blobs explain, (centres, colours, ellipses,
    areas) of the blobs not cut by the image border, or None) or None when the pass finds
    nothing.
    """
    h, w = free.shape
    xf, yf = x.reshape(-1), y.reshape(-1)
    # OpenCV's centroids are integer coordinate sums over the area: the seeds' centres of mass.
    n_seed, seed_lab, stats, centroids = cv2.connectedComponentsWithStats(
        seeds.view(np.uint8), connectivity=4, ltype=cv2.CV_32S
    )
    seed_area = stats[:, cv2.CC_STAT_AREA]
    good = seed_area >= min_seed_area
    good[0] = False
    if not good.any():
        return None
    seed_px = _nonzero(seeds)
    lab = seed_lab.reshape(-1)[seed_px]
    area = np.maximum(seed_area, 1)
    mean_x = (np.bincount(lab, xf[seed_px], n_seed) / area).astype(np.float32)
    mean_y = (np.bincount(lab, yf[seed_px], n_seed) / area).astype(np.float32)
    centre_x, centre_y = centroids[:, 0], centroids[:, 1]

    # Stage 2: each seed regrows over the free pixels close to its mean colour, one pixel ring
    # per step (alternating cross and square steps approximate a Euclidean disk). A pixel is
    # tested once, against the seed that reaches it first, and joins when close.
    kept = good[lab]
    seed_px, lab = seed_px[kept], lab[kept]
    near, rim = _close_to_mean(xf, yf, seed_px, lab, mean_x, mean_y, params)
    owner = np.zeros((h, w), dtype=np.uint16 if n_seed < 2**16 else np.float32)
    owner_flat = owner.reshape(-1)
    joined = seed_px[near]
    owner_flat[joined] = lab[near]
    rims = [seed_px[rim & ~near]]
    rim_owners = [lab[rim & ~near]]
    untested = free.copy()
    untested_flat = untested.reshape(-1)
    untested_flat[seed_px] = False
    recent = [joined, joined]  # pixels that joined in the last two steps
    for step in range(int(np.ceil(params.regrow_radius_px))):
        square = step % 2 == 1
        grew = np.concatenate(recent)
        if len(grew) > h * w // 64:
            grown = cv2.dilate(owner, _SQUARE if square else _CROSS)
            front = _nonzero(untested & (grown > 0))
            reached = grown.reshape(-1)[front].astype(np.intp)
        else:  # a thin front: step from the pixels that just joined, not the whole image
            front, reached = _sparse_front(grew, owner_flat[grew], untested_flat, w, square)
        if len(front) == 0:
            break
        near, rim = _close_to_mean(xf, yf, front, reached, mean_x, mean_y, params)
        owner_flat[front[near]] = reached[near]
        untested_flat[front] = False
        rims.append(front[rim & ~near])
        rim_owners.append(reached[rim & ~near])
        recent = [recent[1], front[near]]
    in_blob = owner > 0
    cand = _nonzero(in_blob)
    accept = in_blob.reshape(-1)
    ol = owner_flat[cand].astype(np.intp)
    rim_cand, rim_ol = np.concatenate(rims), np.concatenate(rim_owners)
    # Touching seeds of dissimilar mean colour (two markers without a gap between them) must
    # not merge through their shared boundary: cut the pixels where the owner changes to a
    # dissimilar one. Seeds of similar colour (fragments of one marker) merge into one blob.
    for step, interior in ((1, cand % w < w - 1), (w, cand < (h - 1) * w)):
        a, oa = cand[interior], ol[interior]
        ob = owner_flat[a + step].astype(np.intp)  # 0 off the blobs
        differ = (ob != oa) & (ob > 0)
        a, oa, ob = a[differ], oa[differ], ob[differ]
        cut = (mean_x[oa] - mean_x[ob]) ** 2 + (mean_y[oa] - mean_y[ob]) ** 2
        a = a[cut >= params.regrow_distance**2]
        accept[a] = False
        accept[a + step] = False
    n_blob, blob_lab = cv2.connectedComponents(
        accept.reshape(h, w).view(np.uint8), connectivity=4, ltype=cv2.CV_32S
    )
    blob_flat = blob_lab.reshape(-1)
    cand_blob = blob_flat[cand]
    # A blob is regrown from a seed's centre of mass: it must contain one.
    cx = np.clip(np.rint(centre_x[good]).astype(np.intp), 0, w - 1)
    cy = np.clip(np.rint(centre_y[good]).astype(np.intp), 0, h - 1)
    seed_blob = np.zeros(n_seed, dtype=np.intp)
    seed_blob[np.flatnonzero(good)] = blob_lab[cy, cx]
    is_blob = np.zeros(n_blob, dtype=bool)
    is_blob[seed_blob] = True
    is_blob[0] = False
    blob_area = np.bincount(cand_blob, minlength=n_blob)
    is_blob &= (blob_area >= min_area) & (blob_area <= params.max_area)
    if not is_blob.any():
        return None
    # A blob cut by the image border is not a whole marker (its centre would be off): its
    # pixels are explained, but it is not reported.
    col = cand % w
    on_border = (cand < w) | (cand >= (h - 1) * w) | (col == 0) | (col == w - 1)
    whole = is_blob & (np.bincount(cand_blob[on_border], minlength=n_blob) == 0)
    explained = np.concatenate([cand[is_blob[cand_blob]], rim_cand[is_blob[seed_blob[rim_ol]]]])
    if not whole.any():
        return explained, None
    index = np.cumsum(whole) - 1  # blob label -> output index (where whole)
    keep = whole[cand_blob]
    pixels, labels = cand[keep], index[cand_blob[keep]]
    return explained, _blob_stats(pixels, labels, int(whole.sum()), xf, yf, w)


def _blob_stats(pixels, labels, n: int, xf: np.ndarray, yf: np.ndarray, w: int):
    """Centres, mean colours, covariances and areas of labelled pixel sets."""
    py, px = np.divmod(pixels, w)
    area = np.bincount(labels, minlength=n)
    cx = np.bincount(labels, px, n) / area
    cy = np.bincount(labels, py, n) / area
    dx, dy = px - cx[labels], py - cy[labels]
    # Each pixel is a unit square: its own second moment, 1/12 per axis, is added so the
    # covariance is that of the covered area rather than of the pixel centres.
    sxx = np.bincount(labels, dx * dx, n) / area + 1 / 12
    syy = np.bincount(labels, dy * dy, n) / area + 1 / 12
    sxy = np.bincount(labels, dx * dy, n) / area
    # The blob's rim is its colour blended with the white gap; its colour is the mean over its
    # core, the pixels more saturated (along the mean colour's ray) than the blob's mean.
    cxp, cyp = xf[pixels], yf[pixels]
    mx, my = np.bincount(labels, cxp, n) / area, np.bincount(labels, cyp, n) / area
    core = cxp * mx[labels] + cyp * my[labels] >= (mx * mx + my * my)[labels]
    n_core = np.bincount(labels, core, n)
    colours = np.stack(
        [np.bincount(labels, cxp * core, n) / n_core, np.bincount(labels, cyp * core, n) / n_core],
        axis=1,
    )
    ellipses = np.stack([np.stack([sxx, sxy], 1), np.stack([sxy, syy], 1)], 1)
    return np.stack([cx, cy], 1), colours, ellipses, area.astype(np.int64)
