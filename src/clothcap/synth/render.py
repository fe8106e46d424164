"""The synthetic studio's renderer: Embree ray casting of the printed cloth and its props.

One image is traced in a few vectorised batches: one Embree call for the primary rays of all
sub-pixel samples, one occlusion call per light for the shadow rays. The cloth is textured
with its printed pattern: every marker triangle in its printed colour, separated from its
neighbours by a thin unprinted (white) gap, found from the hit's barycentric coordinates; the
back of the cloth is unprinted fabric. Shading is Lambertian under point and directional
lights plus ambient light, in linear RGB; the sensor adds shot and read noise and encodes
8-bit sRGB. Eye rays come from ``Camera.rays`` (which undistorts), so images carry the
calibrated lens distortion.

The real camera (docs/studio.md) adds, when asked: soft shadows from spherical lights and one
bounce of indirect light gathered at the mesh vertices (``Studio.light_radius_m``,
``indirect_samples``), ink bleed and weave (``PrintedCloth.fabric``), and the real sensor
(``RenderOptions.real``: ``clothcap.synth.sensor``) with JPEG 4:2:0 (``encode_jpeg``).

Alongside each image the renderer returns the *marker-id image*: the marker whose printed
front-side area the ray through each pixel centre hits, -1 elsewhere.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import embreex.mesh_construction as _mc
import embreex.rtcore_scene as _rs
import numpy as np

from clothcap.camera.model import Camera
from clothcap.errors import ClothcapError
from clothcap.pattern.colour import linear_to_srgb, srgb_to_linear
from clothcap.pattern.design import Pattern
from clothcap.synth.defaults import NOISE_SIGMA, SUPERSAMPLE
from clothcap.synth.fabric import Fabric, printed_colours, weave
from clothcap.synth.sensor import (
    ColourResponse,
    RealCamera,
    RealImperfections,
    apply_colour_response,
    real_sensor,
)

#: Shadow-ray origins are pushed this far off the surface (metres) to miss their own triangle.
SHADOW_EPSILON_M = 2e-4
#: Smooth (interpolated) normals are used only where they are within ~60 degrees of the face
#: normal, so creases such as a cup's rim stay sharp.
_SMOOTH_COS = 0.5


# --------------------------------------------------------------------------- scene description
@dataclass(frozen=True)
class PointLight:
    """A point light.

    Attributes
    ----------
    position_m : (3,) float, metres
        Where the light is.
    intensity : (3,) float
        Linear RGB irradiance on a surface 1 m away facing the light.
    """

    position_m: np.ndarray
    intensity: np.ndarray


@dataclass(frozen=True)
class DirectionalLight:
    """A distant light.

    Attributes
    ----------
    direction : (3,) float
        Unit vector from the scene towards the light.
    irradiance : (3,) float
        Linear RGB irradiance on a surface facing the light.
    """

    direction: np.ndarray
    irradiance: np.ndarray


@dataclass(frozen=True)
class Studio:
    """The lights and the unlit surroundings.

    Attributes
    ----------
    lights : tuple of PointLight or DirectionalLight
        The lights.
    ambient : (3,) float
        Linear RGB irradiance reaching every surface (no shadows).
    background_rgb : (3,) float
        Linear RGB radiance where a ray hits nothing.
    floor_rgb : (3,) float
        Linear albedo of the floor plane.
    floor_half_size_m : float, metres
        The floor is a square of twice this side around the origin.
    light_radius_m : float, metres
        Radius of each point light's sphere (soft shadows); 0 = a point.
    light_samples : int
        Shadow rays per light and shading point when ``light_radius_m`` > 0.
    indirect_samples : int
        Cosine-weighted rays per mesh vertex (and side) gathering one bounce of indirect
        light (floor, cloth and props, lit directly, and the ambient sky), interpolated
        across the faces; 0 = the uniform, unshadowed ``ambient``.
    """

    lights: tuple
    ambient: np.ndarray = dataclasses.field(default_factory=lambda: np.full(3, 0.12))
    background_rgb: np.ndarray = dataclasses.field(
        default_factory=lambda: np.array([0.018, 0.02, 0.024])
    )
    floor_rgb: np.ndarray = dataclasses.field(default_factory=lambda: np.array([0.3, 0.29, 0.27]))
    floor_half_size_m: float = 20.0
    light_radius_m: float = 0.0
    light_samples: int = 1
    indirect_samples: int = 0

    @property
    def global_illumination(self) -> bool:
        """Whether shading samples area lights or indirect light (the real camera's light)."""
        return self.light_radius_m > 0 or self.indirect_samples > 0


@dataclass(frozen=True)
class Surface:
    """A uniformly coloured triangle mesh (a cup, an arm).

    Attributes
    ----------
    name : str
        The prop's name.
    vertices : (n, 3) float, metres
        Its vertices.
    faces : (f, 3) int
        Its triangles.
    rgb : (3,) float
        Linear albedo.
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    rgb: np.ndarray


@dataclass(frozen=True)
class PrintedCloth:
    """The cloth with its printed pattern.

    Attributes
    ----------
    vertices : (V, 3) float, metres
        The cloth's vertices.
    faces : (M, 3) int
        One triangle per marker; the printed (front) side is the one ``cross(v1 - v0, v2 - v0)``
        points to.
    printed_albedo : (M, 3) float
        Linear albedo of each marker's ink.
    fabric_albedo : (3,) float
        Linear albedo of the unprinted fabric (gaps and back side).
    gap_fraction : float
        Width of the white gap between printed triangles over the edge.
    fabric : Fabric or None
        Ink bleed and weave (``clothcap.synth.fabric``); None = a sharp print on smooth
        fabric.
    """

    vertices: np.ndarray
    faces: np.ndarray
    printed_albedo: np.ndarray
    fabric_albedo: np.ndarray
    gap_fraction: float
    fabric: Fabric | None = None

    @property
    def printed_barycentric_min(self) -> float:
        """Smallest barycentric coordinate of a printed point.

        A gap of width g between equilateral triangles of edge e leaves each point printed
        when its distance to every edge, ``b_k * e * sqrt(3) / 2``, is at least ``g / 2``.
        """
        return self.gap_fraction / np.sqrt(3.0)

    @property
    def printed_area_fraction(self) -> float:
        """Printed area over the triangle area: the inner triangle is scaled by 1 - 3 b_min."""
        return (1.0 - 3.0 * self.printed_barycentric_min) ** 2


@dataclass(frozen=True)
class SceneGeometry:
    """Everything a ray can hit at one instant.

    Attributes
    ----------
    cloth : PrintedCloth
        The printed cloth.
    surfaces : tuple of Surface
        The props.
    floor_z : float or None, metres
        Height of the floor plane, None for no floor.
    """

    cloth: PrintedCloth
    surfaces: tuple[Surface, ...] = ()
    floor_z: float | None = None

    def lerp(self, other: SceneGeometry, t: float) -> SceneGeometry:
        """The geometry a fraction ``t`` of the way to ``other`` (same topology)."""
        cloth = dataclasses.replace(
            self.cloth, vertices=(1 - t) * self.cloth.vertices + t * other.cloth.vertices
        )
        surfaces = tuple(
            dataclasses.replace(a, vertices=(1 - t) * a.vertices + t * b.vertices)
            for a, b in zip(self.surfaces, other.surfaces, strict=True)
        )
        return SceneGeometry(cloth, surfaces, self.floor_z)


def printed_cloth(
    pattern: Pattern,
    vertices: np.ndarray,
    faces: np.ndarray | None = None,
    *,
    gap_fraction: float = 0.09,
    fabric_albedo: float = 0.85,
    fabric: Fabric | None = None,
    print_seed: int | None = None,
) -> PrintedCloth:
    """The printed cloth of ``pattern`` at ``vertices``.

    Parameters
    ----------
    pattern : Pattern
        The pattern (its printed colours).
    vertices : (V, 3) float, metres
        In garment vertex order (or any order ``faces`` indexes).
    faces : (M, 3) int, optional
        Defaults to the garment's faces.
    gap_fraction : float in [0, 0.5)
        White gap between printed triangles, over the edge.
    fabric_albedo : float
        Linear albedo of the white fabric; ink multiplies it.
    fabric : Fabric or None
        Ink bleed and weave.
    print_seed : int or None
        The garment's printer profile (``fabric.printed_colours``): the ink is the
        profile's rendition of ``pattern.printed_rgb``; None = exact colours.

    Returns
    -------
    PrintedCloth
        The cloth to render.

    Raises
    ------
    ClothcapError
        When ``gap_fraction`` is outside [0, 0.5).
    """
    faces = pattern.garment.faces if faces is None else np.asarray(faces)
    vertices = np.asarray(vertices, dtype=np.float64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or not np.isfinite(vertices).all():
        raise ValueError(f"vertices must be a finite (V, 3) array, got shape {vertices.shape}")
    if faces.shape != (pattern.n_markers, 3) or faces.max() >= len(vertices):
        raise ValueError("faces must be (M, 3) indices into vertices, one per marker")
    if not 0 <= gap_fraction < 0.5:
        raise ClothcapError(f"gap fraction {gap_fraction} is outside [0, 0.5)")
    srgb = (
        pattern.printed_rgb
        if print_seed is None
        else printed_colours(pattern.printed_rgb, print_seed)
    )
    ink = srgb_to_linear(srgb)
    return PrintedCloth(
        vertices=vertices,
        faces=faces.astype(np.int64),
        printed_albedo=fabric_albedo * ink,
        fabric_albedo=np.full(3, float(fabric_albedo)),
        gap_fraction=float(gap_fraction),
        fabric=fabric,
    )


# --------------------------------------------------------------------------- options and output
@dataclass(frozen=True)
class RenderOptions:
    """How a camera forms its image.

    Attributes
    ----------
    supersample : int
        s x s stratified samples per pixel (anti-aliasing) where a pixel may hold an edge (its
        surface, marker, gap or shadow differs from a neighbour's; the rest are shaded once at
        their centre); 1 = pixel centres only.
    noise_sigma : float
        Gaussian read noise, fraction of full scale (linear).
    full_well : float
        Electrons at full scale for shot noise (variance = signal / full_well); 0 for none.
    defocus_sigma_px : float, pixels
        Gaussian blur of the optics (0 = sharp).
    motion_blur : float
        Fraction of the frame interval the shutter is open (used by the scene writer, which
        passes the geometry across the shutter to ``render_view``).
    exposure : float
        Scale of scene radiance onto the sensor's full scale.
    jpeg_quality : int in [1, 100] or None
        The camera delivers JPEG at this quality.
    real : RealCamera or None
        The real camera's sensor (Bayer mosaic, demosaicing, Poisson-Gaussian noise, optical
        blur; ``clothcap.synth.sensor``) in place of the clean one (``noise_sigma``,
        ``full_well`` and ``defocus_sigma_px`` then unused); its JPEG is 4:2:0.
    imperfections : RealImperfections
        With ``real``: which of the real camera's imperfections are on (the scene writer
        applies the light, fabric and colour response; ``sensor`` off keeps the clean
        sensor above).
    """

    supersample: int = SUPERSAMPLE
    noise_sigma: float = NOISE_SIGMA
    full_well: float = 2000.0
    defocus_sigma_px: float = 0.0
    motion_blur: float = 0.0
    exposure: float = 1.0
    jpeg_quality: int | None = None
    real: RealCamera | None = None
    imperfections: RealImperfections = RealImperfections()

    def __post_init__(self) -> None:
        if int(self.supersample) != self.supersample or self.supersample < 1:
            raise ClothcapError(f"supersample must be a positive integer, got {self.supersample}")
        if self.noise_sigma < 0 or self.full_well < 0 or self.defocus_sigma_px < 0:
            raise ClothcapError("noise sigma, full well and defocus must not be negative")
        if not 0 <= self.motion_blur <= 1:
            raise ClothcapError(f"motion blur {self.motion_blur} is outside [0, 1] (shutter)")
        if self.jpeg_quality is not None and not 1 <= self.jpeg_quality <= 100:
            raise ClothcapError(f"JPEG quality {self.jpeg_quality} is outside [1, 100]")


@dataclass(frozen=True)
class Render:
    """One rendered view.

    Attributes
    ----------
    image : (h, w, 3) uint8
        sRGB, as the camera delivers it (after JPEG if requested).
    marker_ids : (h, w) int32
        Marker whose printed front hits the pixel-centre ray, or -1.
    encoded : bytes or None
        The JPEG file when ``jpeg_quality`` is set.
    """

    image: np.ndarray
    marker_ids: np.ndarray
    encoded: bytes | None = None


@dataclass(frozen=True)
class ViewRays:
    """A camera's eye rays, reusable across frames (undistorting is the slow part).

    Attributes
    ----------
    origin : (3,) float, metres
        The camera centre.
    samples : (h, w, s*s, 3) float32
        Unit directions of the sub-pixel samples.
    centres : (h, w, 3) float32
        Unit directions through the pixel centres.
    """

    origin: np.ndarray
    samples: np.ndarray
    centres: np.ndarray


def view_rays(camera: Camera, supersample: int = 2) -> ViewRays:
    """The eye rays of every pixel of ``camera``, ``supersample`` x ``supersample`` each.

    Parameters
    ----------
    camera : Camera
        The camera (distortion included).
    supersample : int
        Samples per pixel side, >= 1.

    Returns
    -------
    ViewRays
        The camera centre, the (h, w, s^2, 3) float32 sample directions and the (h, w, 3)
        pixel-centre directions (unit vectors).

    Raises
    ------
    ClothcapError
        When ``supersample`` is not a positive integer.
    """
    s = int(supersample)
    if s < 1:
        raise ClothcapError(f"supersample must be a positive integer, got {supersample}")
    w, h = camera.size
    offsets = (np.arange(s) + 0.5) / s - 0.5
    oy, ox = np.meshgrid(offsets, offsets, indexing="ij")
    yy, xx = np.mgrid[0:h, 0:w]
    px = xx[:, :, None] + ox.ravel()[None, None, :]
    py = yy[:, :, None] + oy.ravel()[None, None, :]
    pixels = np.stack([px, py], axis=-1).reshape(-1, 2)
    _, d = camera.rays(pixels)
    samples = d.astype(np.float32).reshape(h, w, s * s, 3)
    if s % 2 == 1:
        centres = samples[:, :, (s * s) // 2].copy()
    else:
        _, dc = camera.rays(np.stack([xx, yy], axis=-1).reshape(-1, 2).astype(np.float64))
        centres = dc.astype(np.float32).reshape(h, w, 3)
    return ViewRays(camera.centre.copy(), samples, centres)


# --------------------------------------------------------------------------- tracing
class _Tracer:
    """An Embree scene of one SceneGeometry, with per-face data of all its meshes stacked.

    Mesh g's faces are global faces ``offsets[g]:offsets[g + 1]``; mesh 0 is the cloth.
    """

    def __init__(self, geometry: SceneGeometry, studio: Studio) -> None:
        self.scene = _rs.EmbreeScene()
        cloth = geometry.cloth
        meshes = [(cloth.vertices, cloth.faces, cloth.printed_albedo)]
        meshes += [(s.vertices, s.faces, s.rgb) for s in geometry.surfaces]
        if geometry.floor_z is not None:
            a, z = studio.floor_half_size_m, geometry.floor_z
            quad = np.array([[-a, -a, z], [a, -a, z], [a, a, z], [-a, a, z]])
            meshes.append((quad, np.array([[0, 1, 2], [0, 2, 3]]), studio.floor_rgb))
        face_normals, corner_normals, albedo, offsets = [], [], [], [0]
        all_vertices, all_normals, all_faces, n_vertices = [], [], [], 0
        for vertices, faces, rgb in meshes:
            vertices = np.asarray(vertices, dtype=np.float64)
            faces = np.asarray(faces, dtype=np.int64)
            _mc.TriangleMesh(self.scene, vertices.astype(np.float32), faces.astype(np.int32))
            fn, vn = _normals(vertices, faces)
            face_normals.append(fn)
            corner_normals.append(vn[faces])
            albedo.append(np.broadcast_to(np.asarray(rgb, dtype=np.float64), (len(faces), 3)))
            offsets.append(offsets[-1] + len(faces))
            all_vertices.append(vertices)
            all_normals.append(vn)
            all_faces.append(faces + n_vertices)
            n_vertices += len(vertices)
        # For the indirect light, gathered at the vertices (``vertex_indirect``).
        self.vertices = np.concatenate(all_vertices).astype(np.float32)
        self.vertex_normals = np.concatenate(all_normals).astype(np.float32)
        self.vertex_faces = np.concatenate(all_faces)
        self._indirect: np.ndarray | None = None
        self.offsets = np.array(offsets)
        self.face_normals = np.concatenate(face_normals).astype(np.float32)
        self.corner_normals = np.concatenate(corner_normals).astype(np.float32)
        self.face_albedo = np.concatenate(albedo).astype(np.float32)
        self.cloth_normals = self.face_normals[: offsets[1]]

    def vertex_indirect(self, cloth: PrintedCloth, studio: Studio) -> np.ndarray:
        """(V, 2, 3) float32: indirect irradiance at every vertex of every mesh, on the side
        its normal points to (0) and the other (1), gathered once per geometry by
        ``studio.indirect_samples`` rays (seeded by nothing but the geometry, so every
        camera sees the same light)."""
        if self._indirect is None:
            rng = np.random.default_rng(0x1D1)
            out = np.empty((len(self.vertices), 2, 3), dtype=np.float32)
            for side, sign in enumerate((1.0, -1.0)):
                normals = np.float32(sign) * self.vertex_normals
                origins = self.vertices + np.float32(SHADOW_EPSILON_M) * normals
                out[:, side] = _indirect_light(self, cloth, studio, origins, normals, rng)
            self._indirect = out
        return self._indirect

    def intersect(self, origins: np.ndarray, directions: np.ndarray) -> dict:
        return self.scene.run(
            np.ascontiguousarray(origins, dtype=np.float32),
            np.ascontiguousarray(directions, dtype=np.float32),
            output=1,
        )

    def occluded(self, origins: np.ndarray, directions: np.ndarray, dists: np.ndarray):
        hit = self.scene.run(
            np.ascontiguousarray(origins, dtype=np.float32),
            np.ascontiguousarray(directions, dtype=np.float32),
            dists=np.ascontiguousarray(dists, dtype=np.float32),
            query="OCCLUDED",
        )
        return hit != -1


def _normals(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit face normals (f, 3) and area-weighted unit vertex normals (n, 3)."""
    p = vertices[faces]
    cross = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    vn = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(vn, faces[:, k], cross)
    fn = cross / np.maximum(np.linalg.norm(cross, axis=1, keepdims=True), 1e-300)
    vn /= np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)
    return fn, vn


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", a, b)


def _marker_of_hits(
    cloth: PrintedCloth, hit: dict, origin: np.ndarray, directions: np.ndarray
) -> np.ndarray:
    """Marker id (n,) of hits on a printed front area, -1 elsewhere.

    Embree finds the triangle; whether the hit is on its printed front is decided in float64
    by ``_printed_hit``, the same arithmetic ``unoccluded_marker_pixels`` uses, so the two
    agree to the last pixel.
    """
    prim = hit["primID"]
    idx = np.flatnonzero(hit["geomID"] == 0)
    marker = np.full(len(prim), -1, dtype=np.int32)
    if len(idx):
        p = cloth.vertices[cloth.faces[prim[idx]]]
        d = directions[idx].astype(np.float64)
        printed = _printed_hit(np.asarray(origin, np.float64), d, p, cloth.printed_barycentric_min)
        marker[idx[printed]] = prim[idx[printed]]
    return marker


def _printed_hit(origin: np.ndarray, d: np.ndarray, p: np.ndarray, b_min: float) -> np.ndarray:
    """Whether rays from ``origin`` along ``d`` (..., 3) meet triangles ``p`` (..., 3, 3)
    from the front, in front of the origin, at barycentric coordinates all >= ``b_min``.

    Moller-Trumbore in float64, written component-wise so that the result of a ray-triangle
    pair does not depend on the shape of the batch it is computed in.
    """
    e1 = p[..., 1, :] - p[..., 0, :]
    e2 = p[..., 2, :] - p[..., 0, :]
    s = origin - p[..., 0, :]

    def dot(a, b):
        return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]

    def cross(a, b):
        return np.stack(
            [
                a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
            ],
            axis=-1,
        )

    q = cross(d, e2)
    det = dot(e1, q)  # = -d . (e1 x e2): positive when the ray meets the front side
    front = det > 0
    inv = 1.0 / np.where(front, det, 1.0)
    r = cross(s, e1)
    u = dot(s, q) * inv
    v = dot(d, r) * inv
    t = dot(e2, r) * inv
    return front & (t > 0) & (np.minimum(np.minimum(u, v), 1.0 - u - v) >= b_min)


def _shade(
    tracer: _Tracer,
    cloth: PrintedCloth,
    studio: Studio,
    origin: np.ndarray,
    directions: np.ndarray,
    rng: np.random.Generator | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Shade unit rays ``directions`` from ``origin``.

    rng : the area-light and indirect samples' generator (``studio.global_illumination``)

    returns : radiance (n, 3) float32 linear RGB; marker id (n,) int32 (-1 none); and a key
        (n,) int64 that differs wherever the image may have an edge: another mesh, another
        cloth triangle, printed or gap, lit or shadowed by each light
    """
    n = len(directions)
    marker_origin = np.asarray(origin, dtype=np.float64)
    origin = marker_origin.astype(np.float32)
    hit = tracer.intersect(np.broadcast_to(origin, (n, 3)), directions)
    marker = _marker_of_hits(cloth, hit, marker_origin, directions)
    radiance = np.empty((n, 3), dtype=np.float32)
    radiance[:] = studio.background_rgb
    geom = hit["geomID"].astype(np.int64)
    key = (geom + 1) << 40
    key |= np.where(geom == 0, hit["primID"].astype(np.int64) << 8, 0)
    key |= (marker >= 0).astype(np.int64) << 7
    idx = np.flatnonzero(geom >= 0)
    if len(idx) == 0:
        return radiance, marker, key
    d = directions[idx]
    face = tracer.offsets[hit["geomID"][idx]] + hit["primID"][idx]
    u, v = hit["u"][idx], hit["v"][idx]
    position = origin + hit["tfar"][idx][:, None] * d
    n_geo = tracer.face_normals[face]
    corners = tracer.corner_normals[face]
    n_smooth = (1 - u - v)[:, None] * corners[:, 0] + u[:, None] * corners[:, 1]
    n_smooth += v[:, None] * corners[:, 2]
    # The cloth's gaps and back are unprinted fabric; everything else has its face albedo.
    albedo = tracer.face_albedo[face]
    fabric = (hit["geomID"][idx] == 0) & (marker[idx] < 0)
    albedo[fabric] = cloth.fabric_albedo
    if cloth.fabric is not None:
        _print_on_fabric(albedo, cloth, hit, idx, marker, d, n_geo)
    # Two-sided surfaces: turn both normals towards the viewer.
    sign = np.where(_dot(n_geo, d) > 0, -1.0, 1.0).astype(np.float32)[:, None]
    n_geo *= sign
    n_smooth *= sign / np.sqrt(np.maximum(_dot(n_smooth, n_smooth), 1e-30))[:, None]
    crease = _dot(n_smooth, n_geo) < _SMOOTH_COS
    n_smooth[crease] = n_geo[crease]
    shadow_origin = position + np.float32(SHADOW_EPSILON_M) * n_geo
    if studio.global_illumination:
        rng = np.random.default_rng(0) if rng is None else rng
        direct, lit_bits = _direct_light(tracer, studio, shadow_origin, n_geo, n_smooth, rng)
        if studio.indirect_samples > 0:
            # Indirect light varies slowly: gathered at the vertices, interpolated here.
            gathered = tracer.vertex_indirect(cloth, studio)
            corner = tracer.vertex_faces[face]
            side = (sign[:, 0] < 0).astype(np.int64)[:, None]
            weights = np.stack([1 - u - v, u, v], axis=1)[..., None]
            irradiance = direct + (weights * gathered[corner, side]).sum(axis=1)
        else:
            irradiance = direct + np.asarray(studio.ambient, dtype=np.float32)
        key[idx] |= lit_bits
        radiance[idx] = albedo * irradiance
        return radiance, marker, key
    irradiance = np.empty((len(idx), 3), dtype=np.float32)
    irradiance[:] = studio.ambient
    for bit, light in enumerate(studio.lights):
        if isinstance(light, PointLight):
            to_light = np.asarray(light.position_m, dtype=np.float32) - position
            dist = np.sqrt(_dot(to_light, to_light))
            to_light /= dist[:, None]
            colour = np.asarray(light.intensity, dtype=np.float32)
        else:
            to_light = np.broadcast_to(np.asarray(light.direction, dtype=np.float32), d.shape)
            dist = np.full(len(idx), 1e4, dtype=np.float32)
            colour = np.asarray(light.irradiance, dtype=np.float32)
        cos = _dot(n_smooth, to_light)
        # Light behind the geometric surface does not reach the side the camera sees.
        lit = np.flatnonzero((cos > 0) & (_dot(n_geo, to_light) > 0))
        if len(lit) == 0:
            continue
        blocked = tracer.occluded(
            shadow_origin[lit], to_light[lit], dist[lit] - 2 * SHADOW_EPSILON_M
        )
        lit = lit[~blocked]
        weight = np.zeros(len(idx), dtype=np.float32)
        weight[lit] = cos[lit] if isinstance(light, DirectionalLight) else cos[lit] / dist[lit] ** 2
        irradiance += weight[:, None] * colour
        key[idx[lit]] |= 1 << (bit % 7)
    radiance[idx] = albedo * irradiance
    return radiance, marker, key


def _print_on_fabric(
    albedo: np.ndarray,
    cloth: PrintedCloth,
    hit: dict,
    idx: np.ndarray,
    marker: np.ndarray,
    d: np.ndarray,
    n_geo: np.ndarray,
) -> None:
    """Ink bleeding into the gaps and the weave's luma, applied to ``albedo`` in place.

    albedo : (len(idx), 3) float32, of the hits ``idx``
    d, n_geo : (len(idx), 3) ray directions and the faces' (unflipped) normals
    """
    fab = cloth.fabric
    on_cloth = hit["geomID"][idx] == 0
    if not on_cloth.any():
        return
    u, v = hit["u"][idx].astype(np.float64), hit["v"][idx].astype(np.float64)
    b = np.minimum(np.minimum(u, v), 1.0 - u - v)
    b_min = cloth.printed_barycentric_min
    width = fab.bleed * b_min
    if width > 0:
        front = _dot(n_geo, d) < 0
        bled = np.flatnonzero(on_cloth & front & (marker[idx] < 0) & (b > b_min - width))
        if len(bled):
            w = fab.bleed_strength * (b[bled] - (b_min - width)) / width
            ink = cloth.printed_albedo[hit["primID"][idx[bled]]]
            albedo[bled] = (1 - w)[:, None] * cloth.fabric_albedo + w[:, None] * ink
    if fab.weave_amplitude > 0:
        sel = np.flatnonzero(on_cloth)
        p = cloth.vertices[cloth.faces[hit["primID"][idx[sel]]]]
        e1 = np.linalg.norm(p[:, 1] - p[:, 0], axis=1)
        e2 = np.linalg.norm(p[:, 2] - p[:, 0], axis=1)
        albedo[sel] *= weave(u[sel] * e1, v[sel] * e2, fab)[:, None].astype(np.float32)


def _ball_points(n: int) -> np.ndarray:
    """(n, 3) float32 points uniform in the unit ball (seeded, fixed)."""
    rng = np.random.default_rng(0xBA11)
    p = rng.standard_normal((n, 3))
    p *= rng.random((n, 1)) ** (1 / 3) / np.linalg.norm(p, axis=1, keepdims=True)
    return p.astype(np.float32)


#: Area-light samples: each shadow ray aims at one of these points of the light's sphere.
_BALL = _ball_points(4096)


def _direct_light(
    tracer: _Tracer,
    studio: Studio,
    shadow_origin: np.ndarray,
    n_geo: np.ndarray,
    n_smooth: np.ndarray,
    rng: np.random.Generator,
    samples: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Direct irradiance (n, 3) from the studio's lights, point lights as spheres of radius
    ``studio.light_radius_m`` sampled ``samples`` times (default ``studio.light_samples``),
    and the edge-key bits (n,) int64 of the lights reaching each point at all."""
    n = len(shadow_origin)
    irradiance = np.zeros((n, 3), dtype=np.float32)
    bits = np.zeros(n, dtype=np.int64)
    for bit, light in enumerate(studio.lights):
        point = isinstance(light, PointLight)
        k = max(1, studio.light_samples if samples is None else samples) if point else 1
        k = k if point and studio.light_radius_m > 0 else 1
        weight = np.zeros(n, dtype=np.float32)
        for _ in range(k):
            if point:
                target = np.asarray(light.position_m, dtype=np.float32)
                if studio.light_radius_m > 0:
                    ball = _BALL[rng.integers(len(_BALL), size=n)]
                    target = target + np.float32(studio.light_radius_m) * ball
                to_light = target - shadow_origin
                dist = np.sqrt(_dot(to_light, to_light))
                to_light = to_light / dist[:, None]
            else:
                to_light = np.broadcast_to(np.asarray(light.direction, np.float32), (n, 3))
                dist = np.full(n, 1e4, dtype=np.float32)
            cos = _dot(n_smooth, to_light)
            lit = np.flatnonzero((cos > 0) & (_dot(n_geo, to_light) > 0))
            if len(lit) == 0:
                continue
            blocked = tracer.occluded(
                shadow_origin[lit], to_light[lit], dist[lit] - 2 * SHADOW_EPSILON_M
            )
            lit = lit[~blocked]
            weight[lit] += cos[lit] if not point else cos[lit] / dist[lit] ** 2
            bits[lit] |= 1 << (bit % 7)
        colour = light.intensity if point else light.irradiance
        irradiance += (weight / k)[:, None] * np.asarray(colour, dtype=np.float32)
    return irradiance, bits


def _indirect_light(
    tracer: _Tracer,
    cloth: PrintedCloth,
    studio: Studio,
    origins: np.ndarray,
    normals: np.ndarray,
    rng: np.random.Generator,
) -> np.ndarray:
    """Irradiance (n, 3) from the hemisphere around unit ``normals`` at ``origins`` (just off
    the surface): one bounce of indirect light.

    ``studio.indirect_samples`` cosine-weighted rays per point; a ray that escapes brings the
    ambient sky (``studio.ambient`` is its irradiance on an open surface), one that meets a
    surface brings that surface's diffuse radiance under the direct light (one sample per
    light) and the sky. Without samples, the uniform, unshadowed ``studio.ambient``.
    """
    n = len(origins)
    k = studio.indirect_samples
    ambient = np.asarray(studio.ambient, dtype=np.float32)
    if k <= 0:
        return np.broadcast_to(ambient, (n, 3)).copy()
    # Cosine-weighted directions about each normal (Malley's method) in a local frame.
    helper = np.where(np.abs(normals[:, :1]) < 0.9, [[1, 0, 0]], [[0, 1, 0]]).astype(np.float32)
    t1 = np.cross(normals, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(normals, t1)
    r = np.sqrt(rng.random((n, k))).astype(np.float32)
    phi = (2 * np.pi * rng.random((n, k))).astype(np.float32)
    z = np.sqrt(np.maximum(1 - r**2, 0))
    dirs = (
        (r * np.cos(phi))[..., None] * t1[:, None]
        + (r * np.sin(phi))[..., None] * t2[:, None]
        + z[..., None] * normals[:, None]
    ).reshape(-1, 3)
    starts = np.repeat(origins, k, axis=0)
    hit = tracer.intersect(starts, dirs)
    incoming = np.broadcast_to(ambient, (n * k, 3)).copy()
    got = np.flatnonzero(hit["geomID"] >= 0)
    if len(got):
        geom = hit["geomID"][got]
        face = tracer.offsets[geom] + hit["primID"][got]
        albedo = tracer.face_albedo[face].copy()
        on_cloth = np.flatnonzero(geom == 0)
        printed = np.zeros(len(got), dtype=bool)
        if len(on_cloth):
            ray = got[on_cloth]
            corners = cloth.vertices[cloth.faces[hit["primID"][ray]]]
            printed[on_cloth] = _printed_hit(
                starts[ray].astype(np.float64),
                dirs[ray].astype(np.float64),
                corners,
                cloth.printed_barycentric_min,
            )
        albedo[(geom == 0) & ~printed] = cloth.fabric_albedo
        n_geo = tracer.face_normals[face]
        sign = np.where(_dot(n_geo, dirs[got]) > 0, -1.0, 1.0).astype(np.float32)[:, None]
        n_geo = n_geo * sign
        position = starts[got] + hit["tfar"][got][:, None] * dirs[got]
        position = position + np.float32(SHADOW_EPSILON_M) * n_geo
        direct, _ = _direct_light(tracer, studio, position, n_geo, n_geo, rng, samples=1)
        incoming[got] = albedo * (direct + ambient)
    return incoming.reshape(n, k, 3).mean(axis=1)


# --------------------------------------------------------------------------- the camera
def render_view(
    camera: Camera,
    geometry: SceneGeometry,
    studio: Studio,
    options: RenderOptions = RenderOptions(),  # noqa: B008 (frozen, immutable default)
    *,
    seed: int = 0,
    rays: ViewRays | None = None,
    shutter: Sequence[SceneGeometry] = (),
    colour: ColourResponse | None = None,
    tracers: dict | None = None,
) -> Render:
    """Render what ``camera`` sees of ``geometry``.

    Parameters
    ----------
    camera : Camera
        Its size, intrinsics, distortion and pose.
    geometry : SceneGeometry
        At the frame instant (gives the marker-id image).
    studio : Studio
        Lights and surroundings.
    options : RenderOptions
        Supersampling, noise, defocus, exposure and JPEG encoding.
    seed : int
        Seed of the sensor noise.
    rays : ViewRays, optional
        Of this camera and ``options.supersample`` (computed if None).
    shutter : sequence of SceneGeometry
        Geometry at K evenly spaced instants over the open shutter (motion blur); empty =
        ``geometry`` for all samples. With K <= supersample^2, sub-pixel sample j is traced
        in ``shutter[j % K]``. With more instants (a long shutter on fast cloth), every pixel
        is first traced at supersample^2 of them spread over the shutter (one sub-pixel
        sample each); pixels where anything changes between those, and their neighbours as
        far as the image moves between two of them, are then traced at every instant (one
        sample each) and averaged over all K: a smear, not ghost copies.
    colour : ColourResponse, optional
        The camera's gain and white balance (None = neutral).
    tracers : dict, optional
        The shutter instants' ray tracers by index, filled and reused across calls, so the
        cameras of one frame build each instant's scene (and gather its indirect light)
        once; None = built for this call only.

    Returns
    -------
    Render
        The sRGB image, its marker-id image and the JPEG file when requested.
    """
    s = options.supersample
    w, h = camera.size
    if rays is None:
        rays = view_rays(camera, s)
    if rays.samples.shape != (h, w, s * s, 3):
        raise ValueError(f"rays do not match camera {camera.name!r} and supersample {s}")
    tracers = {} if tracers is None else tracers
    tracer = _Tracer(geometry, studio)
    origin = rays.origin
    rng = None
    if studio.global_illumination:
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x11647]))
    centre, ids, key = _shade(
        tracer, geometry.cloth, studio, origin, rays.centres.reshape(-1, 3), rng
    )
    samples = rays.samples.reshape(h * w, s * s, 3)

    def instant(k: int):
        geo = shutter[k]
        if geo is geometry:
            return tracer, geo
        if k not in tracers:
            tracers[k] = _Tracer(geo, studio)
        return tracers[k], geo

    if s == 1:
        linear = centre
    elif shutter and len(shutter) <= s * s:
        # Motion blur: every pixel needs its samples spread over the shutter.
        linear = np.zeros((h * w, 3), dtype=np.float32)
        for k in range(len(shutter)):
            cols = np.arange(k, s * s, len(shutter))
            tr, geo = instant(k)
            rgb, _, _ = _shade(tr, geo.cloth, studio, origin, samples[:, cols].reshape(-1, 3), rng)
            linear += rgb.reshape(h * w, len(cols), 3).sum(axis=1)
        linear /= s * s
    elif shutter:
        linear = _long_shutter(camera, rays, shutter, instant, studio, s, rng)
    else:
        # Adaptive anti-aliasing: only pixels whose key differs from a neighbour's can hold
        # an edge (of a silhouette, a printed triangle or a shadow); only they are sampled.
        edge = _edge_pixels(key.reshape(h, w)).ravel()
        linear = centre
        sel = np.flatnonzero(edge)
        if len(sel):
            rgb, _, _ = _shade(
                tracer, geometry.cloth, studio, origin, samples[sel].reshape(-1, 3), rng
            )
            linear[sel] = rgb.reshape(len(sel), s * s, 3).mean(axis=1)
    linear = linear.reshape(h, w, 3).astype(np.float64)
    if options.real is None or not options.imperfections.sensor:
        if colour is not None:
            linear = apply_colour_response(linear, colour)
        image, encoded = _sensor(linear, options, seed)
    else:
        response = colour if colour is not None else ColourResponse(1.0, np.ones(3))
        image = real_sensor(linear, response, options.real, options.exposure, _rng(seed))
        encoded = None
        if options.jpeg_quality is not None:
            image, encoded = encode_jpeg(image, options.jpeg_quality)
    return Render(image, ids.reshape(h, w), encoded)


def shutter_path_px(camera: Camera, vertices: Sequence[np.ndarray]) -> float:
    """How far the image of the fastest point moves over a shutter, in pixels.

    Parameters
    ----------
    camera : Camera
    vertices : sequence of (V, 3) float, metres
        The same points at successive instants across the shutter.

    Returns
    -------
    float
        The longest path, summed over the instants, of a point in front of the camera.
    """
    if len(vertices) < 2:
        return 0.0
    pts = np.stack([np.asarray(v, dtype=np.float64) for v in vertices])
    front = (camera.depth(pts.reshape(-1, 3)).reshape(pts.shape[:2]) > 0).all(axis=0)
    if not front.any():
        return 0.0
    px = camera.project(pts[:, front].reshape(-1, 3)).reshape(len(pts), -1, 2)
    return float(np.linalg.norm(np.diff(px, axis=0), axis=2).sum(axis=0).max())


def _long_shutter(camera, rays, shutter, instant, studio, s, rng) -> np.ndarray:
    """(h*w, 3) linear radiance over more shutter instants than sub-pixel samples."""
    w, h = camera.size
    n_k, s2 = len(shutter), s * s
    samples = rays.samples.reshape(h * w, s2, 3)
    # s^2 base instants spread over the shutter, one sub-pixel sample each, at every pixel.
    base = np.minimum(((np.arange(s2) + 0.5) * n_k / s2).astype(int), n_k - 1)
    total = np.zeros((h * w, 3), dtype=np.float32)
    keys = np.empty((s2, h * w), dtype=np.int64)
    for j, k in enumerate(base):
        tr, geo = instant(int(k))
        rgb, _, keys[j] = _shade(tr, geo.cloth, studio, rays.origin, samples[:, j], rng)
        total += rgb
    still = (keys == keys[0]).all(axis=0).reshape(h, w)
    # The image moves up to this far between two base instants: a pixel that far from a
    # change may have been crossed by an edge that no base instant saw.
    step = shutter_path_px(camera, [g.cloth.vertices for g in shutter]) / s2
    radius = int(np.ceil(step)) + 1
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    still = cv2.erode((still & ~_edge_pixels(keys[0].reshape(h, w))).astype(np.uint8), kernel)
    moving = np.flatnonzero(~still.astype(bool).ravel())
    linear = total / s2
    if len(moving):
        acc = total[moving].copy()
        rest = np.setdiff1d(np.arange(n_k), base)
        for i, k in enumerate(rest):
            tr, geo = instant(int(k))
            d = samples[moving, (i + 1) % s2]
            rgb, _, _ = _shade(tr, geo.cloth, studio, rays.origin, d, rng)
            acc += rgb
        linear[moving] = acc / n_k
    return linear


def _rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), 0x5E4507]))


def encode_jpeg(image: np.ndarray, quality: int) -> tuple[np.ndarray, bytes]:
    """An RGB image through a camera's JPEG encoder: baseline, 4:2:0 chroma subsampling.

    Parameters
    ----------
    image : (h, w, 3) uint8, RGB
    quality : int in [1, 100]

    Returns
    -------
    ((h, w, 3) uint8, bytes)
        The decoded image, as a reader sees it, and the JPEG file.
    """
    ok, buf = cv2.imencode(
        ".jpg",
        cv2.cvtColor(image, cv2.COLOR_RGB2BGR),
        [
            cv2.IMWRITE_JPEG_QUALITY,
            int(quality),
            cv2.IMWRITE_JPEG_SAMPLING_FACTOR,
            cv2.IMWRITE_JPEG_SAMPLING_FACTOR_420,
        ],
    )
    if not ok:
        raise ClothcapError("JPEG encoding failed")
    decoded = cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    return decoded, buf.tobytes()


def _edge_pixels(key: np.ndarray) -> np.ndarray:
    """(h, w) bool: pixels whose key differs from one of their 8 neighbours'."""
    edge = np.zeros(key.shape, dtype=bool)
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = key[max(dy, 0) :, max(dx, 0) : key.shape[1] + min(dx, 0)]
        b = key[: key.shape[0] - dy, max(-dx, 0) : key.shape[1] - max(dx, 0)]
        diff = a != b
        edge[max(dy, 0) :, max(dx, 0) : key.shape[1] + min(dx, 0)] |= diff
        edge[: key.shape[0] - dy, max(-dx, 0) : key.shape[1] - max(dx, 0)] |= diff
    return edge


def _sensor(linear: np.ndarray, options: RenderOptions, seed: int):
    """Optics blur, sensor noise, sRGB 8-bit encoding and (optionally) JPEG."""
    signal = linear * options.exposure
    if options.defocus_sigma_px > 0:
        signal = cv2.GaussianBlur(signal, (0, 0), options.defocus_sigma_px)
    rng = np.random.default_rng(seed)
    variance = np.full_like(signal, options.noise_sigma**2)
    if options.full_well > 0:
        variance += np.clip(signal, 0, None) / options.full_well
    signal = signal + np.sqrt(variance) * rng.standard_normal(signal.shape)
    image = np.round(linear_to_srgb(np.clip(signal, 0.0, 1.0)) * 255.0).astype(np.uint8)
    if options.jpeg_quality is None:
        return image, None
    ok, buf = cv2.imencode(
        ".jpg",
        cv2.cvtColor(image, cv2.COLOR_RGB2BGR),
        [cv2.IMWRITE_JPEG_QUALITY, options.jpeg_quality],
    )
    if not ok:
        raise ClothcapError("JPEG encoding failed")
    decoded = cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    return decoded, buf.tobytes()


# --------------------------------------------------------------------------- ground truth
def projected_marker_area(
    camera: Camera, vertices: np.ndarray, faces: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Pixel area of each marker's triangle seen from its front, and whether it faces us.

    Parameters
    ----------
    camera : Camera
        The camera.
    vertices : (V, 3) float, metres
        The cloth's vertices.
    faces : (M, 3) int
        The markers' triangles.

    Returns
    -------
    area : (M,) float, pixels
        0 when back-facing, behind the camera or entirely outside the image.
    front_facing : (M,) bool
        True where the printed front faces the camera.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    p = vertices[faces]
    normal = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    front = np.einsum("ij,ij->i", normal, camera.centre - p.mean(axis=1)) > 0
    in_front = (camera.depth(p.reshape(-1, 3)).reshape(-1, 3) > 0).all(axis=1)
    px = camera.project(p.reshape(-1, 3)).reshape(-1, 3, 2)
    e1, e2 = px[:, 1] - px[:, 0], px[:, 2] - px[:, 0]
    area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    w, h = camera.size
    inside = (px[..., 0] >= -0.5) & (px[..., 0] <= w - 0.5)
    inside &= (px[..., 1] >= -0.5) & (px[..., 1] <= h - 0.5)
    keep = front & in_front & inside.any(axis=1)
    return np.where(keep, area, 0.0), front


def marker_pixel_counts(marker_ids: np.ndarray, n_markers: int) -> np.ndarray:
    """Pixels of each marker in a marker-id image.

    Parameters
    ----------
    marker_ids : int array
        A marker-id image (-1 = none), any shape.
    n_markers : int
        M.

    Returns
    -------
    (M,) int32
        Pixel counts.

    Examples
    --------
    >>> marker_pixel_counts(np.array([[0, 0, -1], [2, 0, -1]]), 3).tolist()
    [3, 0, 1]
    """
    ids = np.asarray(marker_ids).ravel()
    return np.bincount(ids[ids >= 0], minlength=n_markers)[:n_markers].astype(np.int32)


def unoccluded_marker_pixels(
    camera: Camera, cloth: PrintedCloth, rays: ViewRays | None = None
) -> np.ndarray:
    """Pixels each marker's printed area would cover if nothing hid it.

    Every pixel-centre ray near a marker (its projected bounding box plus a pixel) is
    intersected with the marker's triangle alone, and counted when it hits the printed front
    area, exactly as the marker-id image does but without occlusion. Back-facing markers and
    markers behind the camera count 0.

    Parameters
    ----------
    camera : Camera
        The camera.
    cloth : PrintedCloth
        The cloth.
    rays : ViewRays, optional
        Of ``camera`` (only ``centres`` is used; computed if None).

    Returns
    -------
    (M,) int32, pixels
        The counts.
    """
    w, h = camera.size
    centres = view_rays(camera, 1).centres if rays is None else rays.centres
    p = np.asarray(cloth.vertices, dtype=np.float64)[cloth.faces]
    origin = camera.centre
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    normal = np.cross(e1, e2)
    ok = np.einsum("ij,ij->i", normal, origin - p.mean(axis=1)) > 0
    ok &= (camera.depth(p.reshape(-1, 3)).reshape(-1, 3) > 0).all(axis=1)
    px = camera.project(p.reshape(-1, 3)).reshape(-1, 3, 2)
    lo = np.maximum(np.floor(px.min(axis=1)) - 1, 0).astype(np.int64)
    hi = np.minimum(np.ceil(px.max(axis=1)) + 1, [w - 1, h - 1]).astype(np.int64)
    ok &= (hi >= lo).all(axis=1)
    counts = np.zeros(len(p), dtype=np.int32)
    idx = np.flatnonzero(ok)
    if len(idx) == 0:
        return counts
    span = hi[idx] - lo[idx] + 1
    kw, kh = int(span[:, 0].max()), int(span[:, 1].max())
    gx, gy = np.meshgrid(np.arange(kw), np.arange(kh))
    # Every marker's box of pixels at once, in chunks bounding memory.
    step = max(1, 1_000_000 // (kw * kh))
    for start in range(0, len(idx), step):
        sel = idx[start : start + step]
        x = lo[sel, 0, None, None] + gx
        y = lo[sel, 1, None, None] + gy
        valid = (x <= hi[sel, 0, None, None]) & (y <= hi[sel, 1, None, None])
        d = centres[np.minimum(y, h - 1), np.minimum(x, w - 1)].astype(np.float64)
        tri = np.broadcast_to(p[sel, None, None], (len(sel), kh, kw, 3, 3))
        hit = _printed_hit(origin, d, tri, cloth.printed_barycentric_min)
        counts[sel] = (valid & hit).sum(axis=(1, 2))
    return counts
