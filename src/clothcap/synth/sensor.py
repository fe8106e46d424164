"""The studio's real camera: what a machine-vision camera does to the light reaching it.

Pure functions over images (linear RGB float arrays unless said otherwise), applied in the
order a camera applies them (``real_sensor``):

1. ``camera_colour_response``: per-camera gain and white balance (a camera's sensitivity,
   its auto white balance settled on a slightly different grey), one exposure per scene;
2. ``optical_blur``: the lens and the sensor's anti-aliasing filter (Gaussian, ~0.5 px);
3. ``mosaic_rggb``: the Bayer colour filter array, one colour per photosite;
4. ``poisson_gaussian_noise``: shot noise (Poisson in electrons) and read noise;
5. quantisation to a 12-bit raw and ``demosaic`` (OpenCV's edge-aware interpolation);
6. sRGB encoding to 8 bits.

Lens distortion is not a function here: the renderer traces each pixel's ray through the
calibrated lens model (``Camera.rays`` undistorts), so the footage carries exactly the
distortion ``calibration.toml`` states (the real camera draws k1 in [-0.15, -0.05],
``REAL_K1_RANGE``). Motion blur is rendered from sub-frame geometry across the shutter
(``clothcap.synth.studio``). See docs/studio.md.

``RealImperfections`` switches the real camera's imperfections one at a time (the ablation of
docs/studio.md, "What each imperfection costs").
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import cv2
import numpy as np

from clothcap.errors import ClothcapError
from clothcap.pattern.colour import linear_to_srgb

#: Radial distortion k1 of the real camera's lenses (k2 stays the clean rig's range).
REAL_K1_RANGE = (-0.15, -0.05)
#: OpenCV names Bayer patterns by the second row's first two pixels: an RGGB sensor (red at
#: pixel (0, 0)) is OpenCV's "BG" pattern.
_DEMOSAIC = {
    "bilinear": cv2.COLOR_BayerBG2RGB,
    "ea": cv2.COLOR_BayerBG2RGB_EA,
    "vng": cv2.COLOR_BayerBG2RGB_VNG,
}
#: Raw bit depth of the simulated sensor.
RAW_BITS = 12


@dataclass(frozen=True)
class RealImperfections:
    """Which of the real camera's imperfections are on (all by default: ``--camera real``).

    Each one off leaves the clean studio's counterpart, so with none on the real camera
    renders exactly the clean studio's images.

    Attributes
    ----------
    light : bool
        Soft area lights and one bounce of indirect light (``studio.REAL_LIGHT``); off: the
        clean studio's point lights and uniform ambient.
    sensor : bool
        The real sensor (``real_sensor``: optical blur, Bayer mosaic and demosaicing,
        Poisson-Gaussian noise, 12-bit raw); off: the clean studio's sensor (Gaussian read
        and shot noise, ``RenderOptions.noise_sigma``, ``full_well``, ``defocus_sigma_px``).
    colour_response : bool
        The scene's exposure (``scene_exposure``) and each camera's gain and white balance
        (``camera_colour_response``); off: exposure 1, neutral cameras.
    fabric : bool
        The print on fabric (``clothcap.synth.fabric``: printer profile, ink bleed, weave);
        off: the exact requested colours on a smooth surface.
    lens : bool
        Lens distortion k1 in ``REAL_K1_RANGE``; off: the clean rig's lenses.
    """

    light: bool = True
    sensor: bool = True
    colour_response: bool = True
    fabric: bool = True
    lens: bool = True

    @classmethod
    def only(cls, names) -> RealImperfections:
        """The imperfections ``names`` on and the others off.

        Parameters
        ----------
        names : iterable of str
            Field names (``"colour-response"`` is read as ``colour_response``).

        Returns
        -------
        RealImperfections

        Raises
        ------
        ClothcapError
            For a name that is not an imperfection.
        """
        fields = cls.names()
        chosen = set()
        for name in names:
            key = str(name).strip().replace("-", "_")
            if key not in fields:
                raise ClothcapError(
                    f"unknown imperfection {name!r}; choose from {', '.join(fields)}"
                )
            chosen.add(key)
        return cls(**{f: f in chosen for f in fields})

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The imperfections' names, in field order.

        Returns
        -------
        tuple of str
        """
        return tuple(f.name for f in dataclasses.fields(cls))

    @property
    def enabled(self) -> tuple[str, ...]:
        """The names of the imperfections that are on, in field order."""
        return tuple(n for n in self.names() if getattr(self, n))


@dataclass(frozen=True)
class ColourResponse:
    """One camera's colour response: linear RGB in, linear RGB out, ``rgb * gain * wb``.

    Attributes
    ----------
    gain : float
        Overall sensitivity (1 = nominal).
    white_balance : (3,) float
        Per-channel factors (1 = neutral).
    """

    gain: float
    white_balance: np.ndarray

    @property
    def factors(self) -> np.ndarray:
        """(3,) float: the per-channel factors ``gain * white_balance``."""
        return self.gain * np.asarray(self.white_balance, dtype=np.float64)


def camera_colour_response(
    seed: int, camera: int, gain_spread: float = 0.07, wb_spread: float = 0.03
) -> ColourResponse:
    """A camera's seeded gain and white balance.

    Parameters
    ----------
    seed : int
        The scene's seed.
    camera : int
        The camera's index in the rig.
    gain_spread : float
        The gain is uniform in ``1 +- gain_spread``.
    wb_spread : float
        Each channel's white balance is uniform in ``1 +- wb_spread``.

    Returns
    -------
    ColourResponse
    """
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xC0105, int(camera)]))
    gain = 1.0 + rng.uniform(-gain_spread, gain_spread)
    wb = 1.0 + rng.uniform(-wb_spread, wb_spread, 3)
    return ColourResponse(float(gain), wb)


def apply_colour_response(linear: np.ndarray, response: ColourResponse) -> np.ndarray:
    """Linear RGB ``(..., 3)`` as the camera records it: each channel times its factor.

    Parameters
    ----------
    linear : (..., 3) float
        Linear RGB.
    response : ColourResponse

    Returns
    -------
    (..., 3) float64
    """
    return np.asarray(linear, dtype=np.float64) * response.factors


def optical_blur(image: np.ndarray, sigma_px: float = 0.5) -> np.ndarray:
    """The lens's blur: a Gaussian of ``sigma_px`` pixels (0 = none).

    Parameters
    ----------
    image : (h, w) or (h, w, c) float
    sigma_px : float

    Returns
    -------
    ndarray, the shape of ``image``, float64
    """
    image = np.asarray(image, dtype=np.float64)
    if sigma_px <= 0:
        return image
    return cv2.GaussianBlur(image, (0, 0), sigma_px, borderType=cv2.BORDER_REFLECT)


def mosaic_rggb(rgb: np.ndarray) -> np.ndarray:
    """The Bayer RGGB mosaic of an RGB image: red at even rows and columns, blue at odd rows
    and columns, green elsewhere.

    Parameters
    ----------
    rgb : (h, w, 3) array

    Returns
    -------
    (h, w) array of ``rgb``'s dtype
    """
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"mosaic_rggb needs an (h, w, 3) image, got shape {rgb.shape}")
    raw = rgb[..., 1].copy()
    raw[0::2, 0::2] = rgb[0::2, 0::2, 0]
    raw[1::2, 1::2] = rgb[1::2, 1::2, 2]
    return raw


def demosaic(raw: np.ndarray, method: str = "ea") -> np.ndarray:
    """RGB from an RGGB mosaic, interpolated by OpenCV.

    Parameters
    ----------
    raw : (h, w) uint8 or uint16
        The mosaic (``mosaic_rggb``); VNG takes uint8 only.
    method : str
        ``bilinear``, ``ea`` (edge-aware) or ``vng`` (variable number of gradients).

    Returns
    -------
    (h, w, 3) array of ``raw``'s dtype, RGB
    """
    if method not in _DEMOSAIC:
        raise ClothcapError(f"unknown demosaicing {method!r}; choose from {sorted(_DEMOSAIC)}")
    raw = np.ascontiguousarray(raw)
    if raw.ndim != 2 or raw.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"demosaic needs an (h, w) uint8 or uint16 mosaic, not {raw.shape}")
    if method == "vng" and raw.dtype != np.uint8:
        raise ValueError("VNG demosaicing takes 8-bit mosaics only")
    return cv2.cvtColor(raw, _DEMOSAIC[method])


def poisson_gaussian_noise(
    signal: np.ndarray, full_well: float, read_sigma: float, rng: np.random.Generator
) -> np.ndarray:
    """Shot and read noise: ``Poisson(signal * full_well) / full_well + N(0, read_sigma^2)``.

    Parameters
    ----------
    signal : ndarray float
        Fraction of full scale (clipped at 0 for the photon count).
    full_well : float
        Electrons at full scale (0: no shot noise).
    read_sigma : float
        Read noise, fraction of full scale.
    rng : numpy.random.Generator

    Returns
    -------
    ndarray float64, the shape of ``signal``
    """
    signal = np.asarray(signal, dtype=np.float64)
    if full_well > 0:
        out = rng.poisson(np.clip(signal, 0, None) * full_well) / full_well
    else:
        out = signal.copy()
    if read_sigma > 0:
        out += read_sigma * rng.standard_normal(signal.shape)
    return out


@dataclass(frozen=True)
class RealCamera:
    """The real camera's sensor settings (one camera's ``ColourResponse`` is separate).

    Attributes
    ----------
    blur_sigma_px : float
        Optical blur, pixels.
    full_well : float
        Electrons at full scale.
    read_sigma : float
        Read noise, fraction of full scale.
    demosaic : str
        ``bilinear``, ``ea`` or ``vng``.
    """

    blur_sigma_px: float = 0.5
    full_well: float = 4000.0
    read_sigma: float = 0.002
    demosaic: str = "ea"


def real_sensor(
    linear: np.ndarray,
    response: ColourResponse,
    camera: RealCamera,
    exposure: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """The 8-bit sRGB image a real camera makes of scene radiance ``linear``.

    Parameters
    ----------
    linear : (h, w, 3) float
        Scene radiance, linear RGB.
    response : ColourResponse
        The camera's gain and white balance.
    camera : RealCamera
    exposure : float
        Scale of radiance onto the sensor's full scale (one per scene).
    rng : numpy.random.Generator
        Noise.

    Returns
    -------
    (h, w, 3) uint8, sRGB
    """
    signal = apply_colour_response(np.asarray(linear) * exposure, response)
    signal = optical_blur(signal, camera.blur_sigma_px)
    raw = poisson_gaussian_noise(mosaic_rggb(signal), camera.full_well, camera.read_sigma, rng)
    top = (1 << RAW_BITS) - 1
    if camera.demosaic == "vng":
        raw8 = np.round(np.clip(raw, 0, 1) * 255).astype(np.uint8)
        rgb = demosaic(raw8, "vng").astype(np.float64) / 255
    else:
        raw16 = np.round(np.clip(raw, 0, 1) * top).astype(np.uint16)
        rgb = demosaic(raw16, camera.demosaic).astype(np.float64) / top
    return np.round(linear_to_srgb(np.clip(rgb, 0.0, 1.0)) * 255.0).astype(np.uint8)


def scene_exposure(seed: int, spread: float = 0.1) -> float:
    """The scene's one exposure, seeded: uniform in ``0.95 +- spread`` of the clean studio's
    (the same for every camera, frame and flat shot, as a rig operator sets it once).

    Parameters
    ----------
    seed : int
        The scene's seed.
    spread : float

    Returns
    -------
    float
    """
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xE7905]))
    return float(0.95 + rng.uniform(-spread, spread))
