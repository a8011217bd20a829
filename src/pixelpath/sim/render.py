"""Synthetic overhead camera frames of ArUco-marked robots, to run the vision stack in the loop.

What is drawn, back to front, for a camera given as a 3x4 projection matrix ``world_to_image``
(metres to pixels, ``c ~ P @ [x, y, z, 1]``; the third row must give positive depth in front of the
camera up to one global sign, as ``K [R | t]`` does):

1. **Floor** (``z = 0``): a periodic top-down texture (light square tiles with darker grout and
   smooth random mottling, ``floor_px_per_m`` texels per metre, seeded by ``floor_texture_seed``)
   warped through the floor homography with ``cv2.warpPerspective`` and wrapped, so the floor is
   unbounded. Image regions above the horizon, if any, are a flat grey.
2. **Obstacles**: ground polygons in metres, drawn as darker floor (anti-aliased, clipped at a near
   plane so polygons that reach behind the camera still draw correctly).
3. **Landmarks**: fixed markers lying on the plane ``z = height_m`` (0 for floor markers) with a
   white quiet zone of ``1.5`` cells around the black border.
4. **Robots**: a dark cylinder of radius ``body_radius_m`` from the floor to the top plate at
   ``marker_height_m``, whose top plate is white with a dark rim and carries the robot's marker,
   centred on the robot's axle point, its top edge (TL -> TR) at the front, so the marker's up axis
   is the robot's heading.

Markers and plates are small canonical images (10 texels per marker cell) warped into their bounding
box, super-sampled up to 4x when the canonical texels are smaller than a pixel and box-filtered back
(``INTER_AREA``), and composited with a premultiplied alpha channel: edges are anti-aliased and land
where the geometry says, which is what the accuracy tests measure against.

Then the lens (optional, ``lens=LensModel(...)``): the scene is rendered for the ideal pinhole
camera on a canvas padded to hold everything the real lens sees, and warped through OpenCV's
radial/tangential distortion ``(k1, k2, p1, p2, k3)`` with ``cv2.remap`` (each output pixel samples
the ideal image at its undistorted position, :meth:`LensModel.undistort_points`, computed once per
renderer). The lens's ``camera_matrix`` must be the intrinsics of the projections rendered with
(``K`` of ``world_to_image = K [R | t]``); ground truth is then distorted too
(:meth:`LensModel.distort_points`), so it is where the markers appear in the distorted frame.

Then the camera: exposure (a gain on the scene values), optical blur (Gaussian, ``blur_px`` sigma),
additive Gaussian sensor noise (``noise_sigma`` grey levels), clipping and 8-bit quantisation, and
JPEG compression at ``jpeg_quality`` (``100`` switches compression off). The output is a grayscale
``(H, W)`` uint8 image, which is what the ArUco detector consumes.

Ground truth is computed from the geometry, never from the image: for each robot the projection of
the 3-D marker centre, the four projected corners in OpenCV's order, the image heading
(``atan2(dv, du)`` of the derivative of the marker-plane homography at the centre along the
heading), and whether the whole marker is in view.

Speed: the warped floor (with obstacles and landmarks) is cached while the camera matrix is
unchanged, so a static camera costs only the robots plus the camera effects per frame; a moving
camera re-warps the floor every frame. ``benchmarks/bench_vision.py`` measures both.

Randomness: only the sensor noise is random. Each frame draws one seed from the given
``numpy.random.Generator`` and fills the noise with ``cv2.randn`` (several times faster than numpy's
normal generator at this size), so frames are deterministic for a given generator state; note this
reseeds OpenCV's per-thread RNG (``cv2.setRNGSeed``).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pixelpath._types import BoolArray, FloatArray
from pixelpath.errors import ConfigError
from pixelpath.vision._cv import aruco_dictionary, require_cv2
from pixelpath.vision.detect import DEFAULT_DICTIONARY
from pixelpath.vision.lens import BoardSpec, LensModel
from pixelpath.vision.markers import pushforward_heading_rad

__all__ = [
    "CLUTTER_KINDS",
    "Landmark",
    "RenderedFrame",
    "Renderer",
    "RendererConfig",
    "plane_to_image",
    "project_points",
    "render_clutter",
]

IntArray = NDArray[np.int64]
F32Array = NDArray[np.float32]

_CELL_TEXELS = 10  # canonical texels per marker cell
_MAX_SUPERSAMPLE = 4
_NEAR_M = 0.01  # near plane for clipping ground polygons [m]
# scene grey levels at exposure 1
_PRINT_BLACK = 22.0
_PRINT_WHITE = 232.0
_RIM = 75.0
_BODY_SIDE = 48.0
_VOID = 90.0
_OBSTACLE_GAIN = 0.45


def _readonly(a: ArrayLike, dtype: Any = np.float64) -> Any:
    out = np.array(a, dtype=dtype, copy=True)
    out.flags.writeable = False
    return out


def _projection(world_to_image: ArrayLike) -> FloatArray:
    p = np.asarray(world_to_image, dtype=np.float64)
    if p.shape != (3, 4):
        raise ConfigError(f"world_to_image must have shape (3, 4), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ConfigError("world_to_image contains NaN or infinity")
    return p


def plane_to_image(world_to_image: ArrayLike, height_m: float) -> FloatArray:
    """Homography from the horizontal plane ``z = height_m`` to the image.

    ``[u, v, 1] ~ P [x, y, h, 1] = [P^0, P^1, h P^2 + P^3] [x, y, 1]``: columns 0 and 1 of the
    projection and ``h`` times column 2 plus column 3.

    Parameters
    ----------
    world_to_image : array_like, shape (3, 4)
        Projection matrix, metres to pixels.
    height_m : float
        Height of the plane above the floor [m]; 0 gives the floor homography.

    Returns
    -------
    ndarray, shape (3, 3)
        ``plane_to_image``: plane coordinates ``(x, y)`` [m] to pixels, same scale as ``P``.
    """
    p = _projection(world_to_image)
    return np.stack([p[:, 0], p[:, 1], height_m * p[:, 2] + p[:, 3]], axis=1)


def project_points(world_to_image: ArrayLike, points_m: ArrayLike) -> FloatArray:
    """Project 3-D points ``(..., 3)`` [m] to pixels ``(..., 2)`` (no visibility test)."""
    p = _projection(world_to_image)
    x = np.asarray(points_m, dtype=np.float64)
    q = x @ p[:, :3].T + p[:, 3]
    out: FloatArray = q[..., :2] / q[..., 2:3]
    return out


def _depth_m(world_to_image: FloatArray, points_m: FloatArray) -> FloatArray:
    """Signed depth along the optical axis [m] (positive in front), for ``P = s K [R | t]``."""
    m = world_to_image[:, :3]
    sign = np.sign(np.linalg.det(m)) or 1.0
    scale = float(np.linalg.norm(m[2]))
    out: FloatArray = sign * (points_m @ m[2] + world_to_image[2, 3]) / scale
    return out


@dataclass(frozen=True, slots=True)
class Landmark:
    """A fixed marker lying on a horizontal plane (the floor by default).

    Attributes
    ----------
    marker_id : int
        Id in the renderer's dictionary.
    center_m : ndarray, shape (2,)
        Centre of the marker in the ground frame [m].
    size_m : float
        Side of the black square [m].
    yaw_rad : float
        Ground-frame direction of the marker's up axis (its TL -> BL edge reversed, i.e. towards the
        top edge) [rad]; 0 points along +x.
    height_m : float
        Height of the plane the marker lies on [m]; 0 is the floor. Landmarks at the robots' marker
        height make stabilisation exact for the marker plane even when the camera translates.
    """

    marker_id: int
    center_m: FloatArray
    size_m: float
    yaw_rad: float = 0.0
    height_m: float = 0.0

    def __post_init__(self) -> None:
        c = _readonly(self.center_m)
        if c.shape != (2,) or not np.all(np.isfinite(c)):
            raise ConfigError(f"landmark.center_m must be 2 finite numbers, got {self.center_m!r}")
        object.__setattr__(self, "center_m", c)
        if not self.size_m > 0:
            raise ConfigError(f"landmark.size_m must be > 0, got {self.size_m}")
        if int(self.marker_id) != self.marker_id or self.marker_id < 0:
            raise ConfigError(f"landmark.marker_id must be an integer >= 0, got {self.marker_id}")
        object.__setattr__(self, "marker_id", int(self.marker_id))

    @classmethod
    def coerce(cls, value: Landmark | Sequence[Any]) -> Landmark:
        """A landmark from itself or ``(marker_id, center_m, size_m[, yaw_rad[, height_m]])``."""
        if isinstance(value, Landmark):
            return value
        if not 3 <= len(value) <= 5:
            raise ConfigError(
                "landmark must be (marker_id, center_m, size_m[, yaw_rad[, height_m]]), "
                f"got {len(value)} items"
            )
        return cls(*value)


@dataclass(frozen=True, slots=True)
class RendererConfig:
    """Everything that fixes how frames look; :class:`Renderer` documents each field."""

    width_px: int
    height_px: int
    marker_dictionary: str = DEFAULT_DICTIONARY
    marker_size_m: float = 0.08
    marker_height_m: float = 0.05
    body_radius_m: float = 0.1
    floor_texture_seed: int = 0
    obstacles: tuple[FloatArray, ...] = ()
    landmarks: tuple[Landmark, ...] = ()
    exposure: float = 1.0
    blur_px: float = 0.6
    noise_sigma: float = 2.0
    jpeg_quality: int = 90
    floor_px_per_m: float = 200.0
    floor_period_m: float = 4.0
    tile_m: float = 0.5
    lens: LensModel | None = None

    def __post_init__(self) -> None:
        for name in ("width_px", "height_px"):
            v = getattr(self, name)
            if int(v) != v or v <= 0:
                raise ConfigError(f"renderer.{name} must be a positive integer, got {v}")
        positive = ("marker_size_m", "body_radius_m", "floor_px_per_m", "floor_period_m", "tile_m")
        for name in positive:
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"renderer.{name} must be > 0, got {v}")
        for name in ("marker_height_m", "blur_px", "noise_sigma"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ConfigError(f"renderer.{name} must be >= 0, got {v}")
        if not (np.isfinite(self.exposure) and self.exposure > 0):
            raise ConfigError(f"renderer.exposure must be > 0, got {self.exposure}")
        if int(self.jpeg_quality) != self.jpeg_quality or not 1 <= self.jpeg_quality <= 100:
            raise ConfigError(
                f"renderer.jpeg_quality must be an integer in [1, 100], got {self.jpeg_quality}"
            )
        tiles = self.floor_period_m / self.tile_m
        if abs(tiles - round(tiles)) > 1e-9:
            raise ConfigError(
                f"renderer.floor_period_m ({self.floor_period_m}) must be a multiple of "
                f"renderer.tile_m ({self.tile_m})"
            )
        obstacles = []
        for i, poly in enumerate(self.obstacles):
            a = _readonly(poly)
            if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] < 3 or not np.all(np.isfinite(a)):
                raise ConfigError(
                    f"renderer.obstacles[{i}] must be a (K, 2) array of K >= 3 finite "
                    f"vertices [m], got shape {a.shape}"
                )
            obstacles.append(a)
        object.__setattr__(self, "obstacles", tuple(obstacles))
        object.__setattr__(self, "landmarks", tuple(Landmark.coerce(lm) for lm in self.landmarks))
        if self.lens is not None:
            if not isinstance(self.lens, LensModel):
                raise ConfigError(
                    f"renderer.lens must be a LensModel, got {type(self.lens).__name__}"
                )
            if self.lens.image_size_px != (self.width_px, self.height_px):
                raise ConfigError(
                    f"renderer.lens.image_size_px must be ({self.width_px}, {self.height_px}), "
                    f"got {self.lens.image_size_px}"
                )


@dataclass(frozen=True, slots=True)
class RenderedFrame:
    """One synthetic frame and its geometric ground truth (all arrays read-only).

    Attributes
    ----------
    image : ndarray, shape (H, W), uint8
        Grayscale frame.
    marker_ids : ndarray, shape (R,), int
        Marker id of each robot, as passed to :meth:`Renderer.render`.
    marker_center_px : ndarray, shape (R, 2)
        Projection of each robot's 3-D marker centre [px].
    marker_corners_px : ndarray, shape (R, 4, 2)
        Projected outer corners of the black square, TL, TR, BR, BL as OpenCV reports them [px].
    marker_heading_img_rad : ndarray, shape (R,)
        ``atan2(dv, du)`` of the derivative of the marker-plane-to-image map at the marker centre
        along the robot's forward axis [rad].
    visible : ndarray, shape (R,), bool
        The whole marker is in front of the camera and inside the image (occlusion by other robots
        is not checked).
    landmark_ids : ndarray, shape (L,), int
    landmark_center_px : ndarray, shape (L, 2)
    landmark_corners_px : ndarray, shape (L, 4, 2)
    landmark_visible : ndarray, shape (L,), bool
        The same for the renderer's landmarks.
    marker_plane_to_image : ndarray, shape (3, 3)
        Homography of the plane ``z = marker_height_m`` (metres to pixels) for this camera.
    """

    image: NDArray[np.uint8]
    marker_ids: IntArray
    marker_center_px: FloatArray
    marker_corners_px: FloatArray
    marker_heading_img_rad: FloatArray
    visible: BoolArray
    landmark_ids: IntArray
    landmark_center_px: FloatArray
    landmark_corners_px: FloatArray
    landmark_visible: BoolArray
    marker_plane_to_image: FloatArray = field(repr=False)


def _gaussian_noise(n: int, corr_texels: float, rng: np.random.Generator) -> FloatArray:
    """Periodic smooth noise on an n x n grid, unit standard deviation."""
    white = rng.standard_normal((n, n))
    f = np.fft.fftfreq(n)
    k2 = f[:, None] ** 2 + f[None, :] ** 2
    spectrum = np.exp(-2.0 * np.pi**2 * corr_texels**2 * k2)
    out = np.fft.ifft2(np.fft.fft2(white) * spectrum).real
    std = float(out.std())
    res: FloatArray = out / std if std > 0 else out
    return res


def _floor_texture(cfg: RendererConfig) -> NDArray[np.uint8]:
    """Top-down periodic floor: texel (i, j) is ground (x, y) = (i, j) / ppm, modulo the period."""
    n = round(cfg.floor_period_m * cfg.floor_px_per_m)
    ppm = n / cfg.floor_period_m
    rng = np.random.default_rng(cfg.floor_texture_seed)
    img = (
        172.0
        + 11.0 * _gaussian_noise(n, 0.15 * ppm, rng)
        + 4.0 * _gaussian_noise(n, 0.02 * ppm, rng)
    )
    img += 2.0 * _gaussian_noise(n, 0.006 * ppm, rng)
    tiles = round(cfg.floor_period_m / cfg.tile_m)
    shade = rng.normal(0.0, 5.0, size=(tiles, tiles))
    x = np.arange(n) / ppm
    tile_idx = np.floor(x / cfg.tile_m).astype(int) % tiles
    img += shade[tile_idx][:, tile_idx]
    # grout lines: anti-aliased coverage of a band of half-width 6 mm around every tile edge
    d = np.abs(((x + cfg.tile_m / 2) % cfg.tile_m) - cfg.tile_m / 2)
    cover_1d = np.clip((0.006 - d) * ppm + 0.5, 0.0, 1.0)
    cover = np.maximum(cover_1d[:, None], cover_1d[None, :])
    img = img * (1.0 - cover) + 118.0 * cover
    out: NDArray[np.uint8] = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    return out


def _clip_halfplane(poly: FloatArray, a: float, b: float, c: float) -> FloatArray:
    """Sutherland-Hodgman: the part of polygon ``(K, 2)`` where ``a x + b y + c >= 0``."""
    if len(poly) == 0:
        return poly
    s = poly @ np.array([a, b]) + c
    out: list[FloatArray] = []
    k = len(poly)
    for i in range(k):
        j = (i + 1) % k
        if s[i] >= 0:
            out.append(poly[i])
        if (s[i] >= 0) != (s[j] >= 0):
            t = s[i] / (s[i] - s[j])
            out.append(poly[i] + t * (poly[j] - poly[i]))
    return np.array(out, dtype=np.float64).reshape(-1, 2)


def _clip_to_box(poly: FloatArray, lo: float, hi_u: float, hi_v: float) -> FloatArray:
    poly = _clip_halfplane(poly, 1.0, 0.0, -lo)
    poly = _clip_halfplane(poly, -1.0, 0.0, hi_u)
    poly = _clip_halfplane(poly, 0.0, 1.0, -lo)
    return _clip_halfplane(poly, 0.0, -1.0, hi_v)


class Renderer:
    """Renders grayscale overhead frames of unicycle robots carrying ArUco markers.

    Parameters
    ----------
    width_px, height_px : int
        Image size [px].
    marker_dictionary : str
        OpenCV predefined ArUco dictionary of all markers drawn (robots and landmarks); default the
        tracker's :data:`~pixelpath.vision.detect.DEFAULT_DICTIONARY`.
    marker_size_m : float
        Side of each robot's black marker square [m]. Default 0.08 m: 32 px in a 1280x720 image of a
        3.2 m wide field, above the ~30 px at which SUBPIX corners stay well under a pixel.
    marker_height_m : float
        Height of the robot's top plate and marker above the floor [m].
    body_radius_m : float
        Radius of the robot's body and top plate [m]; must leave a quiet zone of at least one marker
        cell around the marker's corners (checked).
    floor_texture_seed : int
        Seed of the floor texture (the texture is fixed per renderer).
    obstacles : sequence of array_like, each shape (K, 2)
        Ground polygons [m], drawn as darker floor.
    landmarks : sequence of Landmark or (marker_id, center_m, size_m[, yaw_rad[, height_m]])
        Fixed markers on the floor.
    exposure : float
        Gain on scene values (1 leaves the floor around grey 170 and the marker's white at 232).
    blur_px : float
        Standard deviation of the Gaussian optical blur [px]; 0 disables it. The default 0.6 px is
        a sharp but real lens.
    noise_sigma : float
        Standard deviation of the additive sensor noise [grey levels]; 0 disables it.
    jpeg_quality : int
        JPEG quality in [1, 100]; 100 disables compression. The default 90 is a typical webcam or
        streaming setting.
    floor_px_per_m : float
        Texels per metre of the top-down floor texture. At 200 (5 mm texels) a 3 m field seen at
        ~2.5 mm per pixel magnifies the texture, which bilinear interpolation keeps smooth, and the
        texture's finest detail (grout lines and mottling of 6-12 mm, with a weak 6 mm component)
        stays coarser than the pixel footprint of tilted views, so it does not alias.
    floor_period_m, tile_m : float
        The floor texture repeats every ``floor_period_m`` metres; tiles are ``tile_m`` wide.
    lens : LensModel, optional
        Lens distortion applied to every frame (see the module docstring); None: an ideal camera.
    """

    def __init__(
        self,
        width_px: int,
        height_px: int,
        *,
        marker_dictionary: str = DEFAULT_DICTIONARY,
        marker_size_m: float = 0.08,
        marker_height_m: float = 0.05,
        body_radius_m: float = 0.1,
        floor_texture_seed: int = 0,
        obstacles: Iterable[ArrayLike] = (),
        landmarks: Iterable[Landmark | Sequence[Any]] = (),
        exposure: float = 1.0,
        blur_px: float = 0.6,
        noise_sigma: float = 2.0,
        jpeg_quality: int = 90,
        floor_px_per_m: float = 200.0,
        floor_period_m: float = 4.0,
        tile_m: float = 0.5,
        lens: LensModel | None = None,
    ) -> None:
        cfg = RendererConfig(
            width_px=width_px,
            height_px=height_px,
            marker_dictionary=marker_dictionary,
            marker_size_m=marker_size_m,
            marker_height_m=marker_height_m,
            body_radius_m=body_radius_m,
            floor_texture_seed=floor_texture_seed,
            obstacles=tuple(np.asarray(o, dtype=np.float64) for o in obstacles),
            landmarks=tuple(Landmark.coerce(lm) for lm in landmarks),
            exposure=exposure,
            blur_px=blur_px,
            noise_sigma=noise_sigma,
            jpeg_quality=jpeg_quality,
            floor_px_per_m=floor_px_per_m,
            floor_period_m=floor_period_m,
            tile_m=tile_m,
            lens=lens,
        )
        self._init(cfg)

    @classmethod
    def from_config(cls, config: RendererConfig) -> Renderer:
        """A renderer for an existing configuration."""
        self = cls.__new__(cls)
        self._init(config)
        return self

    def _init(self, cfg: RendererConfig) -> None:
        self._cv2 = require_cv2()
        self._config = cfg
        self._dictionary = aruco_dictionary(cfg.marker_dictionary)
        self._dictionary_size = int(self._dictionary.bytesList.shape[0])
        self._cells = int(self._dictionary.markerSize) + 2
        cell_m = cfg.marker_size_m / self._cells
        half_diag = cfg.marker_size_m / np.sqrt(2.0)
        if half_diag + cell_m > 0.9 * cfg.body_radius_m:
            raise ConfigError(
                f"renderer.body_radius_m ({cfg.body_radius_m}) is too small for a "
                f"{cfg.marker_size_m} m marker: need > {(half_diag + cell_m) / 0.9:.4f} m for a "
                "one-cell quiet zone inside the rim"
            )
        for lm in cfg.landmarks:
            self._check_id(lm.marker_id, "landmark")
        period = _floor_texture(cfg)
        self._floor_ppm = period.shape[0] / cfg.floor_period_m
        self._floor = np.ascontiguousarray(np.tile(period, (2, 2)))
        self._plates: dict[int, tuple[F32Array, float]] = {}
        self._landmark_patches = [self._landmark_patch(lm) for lm in cfg.landmarks]
        self._background_key: bytes | None = None
        self._background: F32Array | None = None
        self._lens_map: tuple[F32Array, F32Array, FloatArray, tuple[int, int]] | None = None

    @property
    def config(self) -> RendererConfig:
        """The frozen configuration of this renderer."""
        return self._config

    # ------------------------------------------------------------------ canonical images
    def _check_id(self, marker_id: int, what: str) -> None:
        if not 0 <= marker_id < self._dictionary_size:
            raise ConfigError(
                f"{what} marker id must be in [0, {self._dictionary_size}) for "
                f"{self._config.marker_dictionary}, got {marker_id}"
            )

    def _marker_image(self, marker_id: int) -> F32Array:
        side = self._cells * _CELL_TEXELS
        bits = self._cv2.aruco.generateImageMarker(self._dictionary, marker_id, side, borderBits=1)
        img: F32Array = (_PRINT_BLACK + (_PRINT_WHITE - _PRINT_BLACK) / 255.0 * bits).astype(
            np.float32
        )
        return img

    def _plate(self, marker_id: int) -> tuple[F32Array, float]:
        """Premultiplied (value, alpha) top plate (2, n, n) and its texel size [m], per id."""
        cached = self._plates.get(marker_id)
        if cached is not None:
            return cached
        cfg = self._config
        m = self._cells * _CELL_TEXELS
        texel_m = cfg.marker_size_m / m
        n = int(np.ceil(2 * cfg.body_radius_m / texel_m)) + 2
        n += (n - m) % 2  # marker centred on whole texels
        c = (n - 1) / 2.0
        ij = np.arange(n) - c
        dist = np.hypot(ij[:, None], ij[None, :])
        radius = cfg.body_radius_m / texel_m
        alpha = np.clip(radius - dist + 0.5, 0.0, 1.0)
        rim = np.clip(dist - 0.9 * radius + 0.5, 0.0, 1.0)
        value = _PRINT_WHITE * (1.0 - rim) + _RIM * rim
        o = (n - m) // 2
        value[o : o + m, o : o + m] = self._marker_image(marker_id)
        plate = np.ascontiguousarray(np.stack([value * alpha, alpha]), dtype=np.float32)
        self._plates[marker_id] = (plate, texel_m)
        return plate, texel_m

    def _landmark_patch(self, lm: Landmark) -> tuple[F32Array, float]:
        m = self._cells * _CELL_TEXELS
        quiet = int(1.5 * _CELL_TEXELS)
        n = m + 2 * quiet
        value = np.full((n, n), _PRINT_WHITE, dtype=np.float32)
        value[quiet : quiet + m, quiet : quiet + m] = self._marker_image(lm.marker_id)
        patch = np.ascontiguousarray(np.stack([value, np.ones_like(value)]), dtype=np.float32)
        return patch, lm.size_m / m

    # ------------------------------------------------------------------ drawing helpers
    def _composite(self, canvas: F32Array, patch: F32Array, patch_to_image: FloatArray) -> None:
        """Warp a premultiplied (value, alpha) patch (2, n, n) into the canvas, super-sampled."""
        cv2 = self._cv2
        h_img, w_img = canvas.shape
        n_rows, n_cols = patch.shape[1:]
        corners = np.array(
            [
                [-0.5, -0.5, 1.0],
                [n_cols - 0.5, -0.5, 1.0],
                [n_cols - 0.5, n_rows - 0.5, 1.0],
                [-0.5, n_rows - 0.5, 1.0],
            ]
        )
        q = corners @ patch_to_image.T
        if not np.all(q[:, 2] * np.sign(q[0, 2]) > 0):
            return
        uv = q[:, :2] / q[:, 2:3]
        x0 = max(int(np.floor(uv[:, 0].min())), 0)
        y0 = max(int(np.floor(uv[:, 1].min())), 0)
        x1 = min(int(np.ceil(uv[:, 0].max())) + 1, w_img)
        y1 = min(int(np.ceil(uv[:, 1].max())) + 1, h_img)
        if x1 <= x0 or y1 <= y0:
            return
        # image pixels per texel (geometric mean of the two axes at the patch centre)
        centre = np.array([(n_cols - 1) / 2.0, (n_rows - 1) / 2.0, 1.0])
        qc = patch_to_image @ centre
        jac = (patch_to_image[:2, :2] * qc[2] - np.outer(qc[:2], patch_to_image[2, :2])) / qc[
            2
        ] ** 2
        px_per_texel = float(np.sqrt(abs(np.linalg.det(jac))))
        s = int(np.clip(np.ceil(1.0 / max(px_per_texel, 1e-9)), 1, _MAX_SUPERSAMPLE))
        # super-sample grid: super pixel I has its centre at image u = x0 - 0.5 + (I + 0.5) / s
        off_u = x0 - 0.5 + 0.5 / s
        off_v = y0 - 0.5 + 0.5 / s
        image_to_super = np.array([[s, 0.0, -s * off_u], [0.0, s, -s * off_v], [0.0, 0.0, 1.0]])
        to_super = image_to_super @ patch_to_image
        size = ((x1 - x0) * s, (y1 - y0) * s)
        # two single-channel warps: OpenCV's float32 path is ~30x faster than for 2 channels
        value, alpha = (
            cv2.warpPerspective(
                patch[k],
                to_super,
                size,
                flags=cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=0,
            )
            for k in (0, 1)
        )
        if s > 1:
            value = cv2.resize(value, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
            alpha = cv2.resize(alpha, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
        roi = canvas[y0:y1, x0:x1]
        roi *= 1.0 - alpha
        roi += value

    def _fill_polygon(
        self, canvas: F32Array, poly_px: FloatArray, *, value: float | None, gain: float = 1.0
    ) -> None:
        """Anti-aliased fill: inside, ``canvas = value`` (``canvas *= gain`` if value is None)."""
        cv2 = self._cv2
        h_img, w_img = canvas.shape
        poly = _clip_to_box(poly_px, -2.0, w_img + 1.0, h_img + 1.0)
        if len(poly) < 3:
            return
        x0 = max(int(np.floor(poly[:, 0].min())), 0)
        y0 = max(int(np.floor(poly[:, 1].min())), 0)
        x1 = min(int(np.ceil(poly[:, 0].max())) + 1, w_img)
        y1 = min(int(np.ceil(poly[:, 1].max())) + 1, h_img)
        if x1 <= x0 or y1 <= y0:
            return
        mask = np.zeros((y1 - y0, x1 - x0), dtype=np.uint8)
        shift = 4
        pts = np.rint((poly - [x0, y0]) * (1 << shift)).astype(np.int32).reshape(-1, 1, 2)
        cv2.fillPoly(mask, [pts], 255, lineType=cv2.LINE_AA, shift=shift)
        alpha = mask.astype(np.float32) * np.float32(1.0 / 255.0)
        roi = canvas[y0:y1, x0:x1]
        if value is None:
            roi *= 1.0 - (1.0 - gain) * alpha
        else:
            roi *= 1.0 - alpha
            roi += np.float32(value) * alpha

    def _ground_polygon_px(
        self, world_to_image: FloatArray, poly_m: FloatArray, height_m: float = 0.0
    ) -> FloatArray:
        """Project a polygon on the plane ``z = height_m``, clipped at the near plane."""
        m = world_to_image[:, :3]
        sign = np.sign(np.linalg.det(m)) or 1.0
        scale = float(np.linalg.norm(m[2]))
        # depth(x, y) = sign * (P20 x + P21 y + P22 h + P23) / |P2,:3| >= near
        a = sign * world_to_image[2, 0] / scale
        b = sign * world_to_image[2, 1] / scale
        c = sign * (world_to_image[2, 2] * height_m + world_to_image[2, 3]) / scale - _NEAR_M
        clipped = _clip_halfplane(poly_m, a, b, c)
        if len(clipped) < 3:
            return clipped
        return project_points(
            world_to_image, np.column_stack([clipped, np.full(len(clipped), height_m)])
        )

    # ------------------------------------------------------------------ frame
    def _background_for(self, world_to_image: FloatArray, size: tuple[int, int]) -> F32Array:
        key = world_to_image.tobytes() + np.asarray(size).tobytes()
        if self._background is not None and key == self._background_key:
            return self._background
        cv2 = self._cv2
        cfg = self._config
        floor_to_image = plane_to_image(world_to_image, 0.0)
        try:
            image_to_floor = np.linalg.inv(floor_to_image)
        except np.linalg.LinAlgError as exc:
            raise ConfigError("world_to_image: the floor homography is singular") from exc
        # texel = ppm * ground, shifted by whole periods so that the ground under the image centre
        # falls in the middle of the 2 x 2 tiled texture: most views then sample inside it, which is
        # several times faster than wrapping every lookup (BORDER_WRAP still covers the rest)
        ppm = self._floor_ppm
        n = self._floor.shape[0] // 2
        w, h = size
        g = image_to_floor @ np.array([(w - 1) / 2.0, (h - 1) / 2.0, 1.0])
        centre = ppm * g[:2] / g[2] if abs(g[2]) > 1e-12 else np.zeros(2)
        shift = n * np.round((centre - n) / n) if np.all(np.abs(centre) < 1e9) else np.zeros(2)
        floor_to_texture = np.array([[ppm, 0.0, -shift[0]], [0.0, ppm, -shift[1]], [0.0, 0.0, 1.0]])
        image_to_texture = floor_to_texture @ image_to_floor
        floor = cv2.warpPerspective(
            self._floor,
            image_to_texture,
            (w, h),
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_WRAP,
        )
        canvas: F32Array = floor.astype(np.float32)
        # above the horizon: the ray meets the floor behind the camera
        sign = np.sign(np.linalg.det(world_to_image[:, :3])) or 1.0
        line = sign * image_to_floor[2]  # > 0 where the floor point is in front
        rect = np.array([[-1.0, -1.0], [w, -1.0], [w, h], [-1.0, h]])
        behind = _clip_halfplane(rect, -line[0], -line[1], -line[2])
        if len(behind) >= 3:
            self._fill_polygon(canvas, behind, value=_VOID)
        for poly in cfg.obstacles:
            px = self._ground_polygon_px(world_to_image, poly)
            if len(px) >= 3:
                self._fill_polygon(canvas, px, value=None, gain=_OBSTACLE_GAIN)
        for lm, (patch, texel_m) in zip(cfg.landmarks, self._landmark_patches, strict=True):
            to_image = plane_to_image(world_to_image, lm.height_m) @ _patch_to_plane(
                patch.shape[1], texel_m, lm.center_m[0], lm.center_m[1], lm.yaw_rad
            )
            self._composite(canvas, patch, to_image)
        canvas.flags.writeable = False
        self._background_key = key
        self._background = canvas
        return canvas

    def _marker_truth(
        self,
        world_to_image: FloatArray,
        centers_m: FloatArray,
        yaw_rad: FloatArray,
        size_m: FloatArray,
        height_m: FloatArray,
    ) -> tuple[FloatArray, FloatArray, FloatArray, BoolArray]:
        """Centre, corners, image heading and visibility of markers, shape (N, ...)."""
        cfg = self._config
        fwd = np.stack([np.cos(yaw_rad), np.sin(yaw_rad)], axis=-1)
        right = np.stack([np.sin(yaw_rad), -np.cos(yaw_rad)], axis=-1)
        half = (0.5 * size_m)[:, None, None]
        # TL, TR, BR, BL in (right, forward) units of half a side
        ab = np.array([[-1.0, 1.0], [1.0, 1.0], [1.0, -1.0], [-1.0, -1.0]])
        corners_m = (
            centers_m[:, None, :]
            + half * ab[None, :, 0:1] * right[:, None, :]
            + half * ab[None, :, 1:2] * fwd[:, None, :]
        )
        z = np.broadcast_to(height_m[:, None, None], (*corners_m.shape[:2], 1))
        corners3 = np.concatenate([corners_m, z], axis=-1)
        centers3 = np.column_stack([centers_m, height_m])
        corners_px = project_points(world_to_image, corners3)
        center_px = project_points(world_to_image, centers3)
        lens = cfg.lens
        if lens is not None:
            corners_px = lens.distort_points(corners_px)
            # the heading through the lens: direction of the image of a short step forward
            step = 1e-4 * (size_m[:, None] if len(size_m) else np.zeros((0, 1)))
            ahead3 = np.column_stack([centers_m + step * fwd, height_m])
            ahead_px = lens.distort_points(project_points(world_to_image, ahead3))
            center_px = lens.distort_points(center_px)
            d = ahead_px - center_px
            heading_lens: FloatArray | None = np.arctan2(d[..., 1], d[..., 0])
        else:
            heading_lens = None
        planes = (
            np.stack([plane_to_image(world_to_image, float(h)) for h in height_m])
            if len(height_m)
            else np.zeros((0, 3, 3))
        )
        heading = (
            pushforward_heading_rad(planes, centers_m, fwd)
            if heading_lens is None
            else heading_lens
        )
        in_front = np.all(_depth_m(world_to_image, corners3) > _NEAR_M, axis=-1)
        in_front &= _depth_m(world_to_image, centers3) > _NEAR_M
        inside = np.all(
            (corners_px[..., 0] >= -0.5)
            & (corners_px[..., 0] <= cfg.width_px - 0.5)
            & (corners_px[..., 1] >= -0.5)
            & (corners_px[..., 1] <= cfg.height_px - 0.5),
            axis=-1,
        )
        return center_px, corners_px, heading, in_front & inside

    def render(
        self,
        world_to_image: ArrayLike,
        poses: ArrayLike,
        marker_ids: ArrayLike,
        rng: np.random.Generator,
    ) -> RenderedFrame:
        """Render one frame.

        Parameters
        ----------
        world_to_image : array_like, shape (3, 4)
            Camera projection, metres to pixels.
        poses : array_like, shape (R, 3)
            Robot poses ``[x_m, y_m, heading_rad]`` in the ground frame; the marker centre is above
            ``(x_m, y_m)`` at ``marker_height_m``.
        marker_ids : array_like of int, shape (R,)
            Marker id of each robot.
        rng : numpy.random.Generator
            Source of the sensor noise (one draw per frame).

        Returns
        -------
        RenderedFrame
            The grayscale image and the ground truth.
        """
        cfg = self._config
        p = _projection(world_to_image)
        pose = (
            np.asarray(poses, dtype=np.float64).reshape(-1, 3)
            if np.size(poses)
            else np.zeros((0, 3))
        )
        if not np.all(np.isfinite(pose)):
            raise ConfigError("poses contain NaN or infinity")
        ids = np.asarray(marker_ids, dtype=np.int64).reshape(-1)
        if ids.shape[0] != pose.shape[0]:
            raise ConfigError(
                f"marker_ids must have one id per pose: got {ids.shape[0]} ids for "
                f"{pose.shape[0]} poses"
            )
        for i in ids:
            self._check_id(int(i), "robot")
        p_ideal, size = self._ideal_canvas(p)
        canvas = self._background_for(p_ideal, size).copy()
        plane = plane_to_image(p_ideal, cfg.marker_height_m)
        order = np.argsort(-_depth_m(p, np.column_stack([pose[:, :2], np.zeros(len(pose))])))
        for r in order:  # far robots first
            x, y, yaw = pose[r]
            self._draw_body(canvas, p_ideal, x, y)
            plate, texel_m = self._plate(int(ids[r]))
            to_image = plane @ _patch_to_plane(plate.shape[1], texel_m, x, y, yaw)
            self._composite(canvas, plate, to_image)
        image = self._camera_effects(self._distort(canvas), rng)
        heights = np.full(len(pose), cfg.marker_height_m)
        center, corners, heading, visible = self._marker_truth(
            p, pose[:, :2], pose[:, 2], np.full(len(pose), cfg.marker_size_m), heights
        )
        lms = cfg.landmarks
        if lms:
            l_center, l_corners, _, l_visible = self._marker_truth(
                p,
                np.array([lm.center_m for lm in lms]),
                np.array([lm.yaw_rad for lm in lms]),
                np.array([lm.size_m for lm in lms]),
                np.array([lm.height_m for lm in lms]),
            )
        else:
            l_center, l_corners, l_visible = (
                np.zeros((0, 2)),
                np.zeros((0, 4, 2)),
                np.zeros(0, bool),
            )
        return RenderedFrame(
            image=_readonly(image, np.uint8),
            marker_ids=_readonly(ids, np.int64),
            marker_center_px=_readonly(center),
            marker_corners_px=_readonly(corners),
            marker_heading_img_rad=_readonly(heading),
            visible=_readonly(visible, np.bool_),
            landmark_ids=_readonly([lm.marker_id for lm in lms], np.int64),
            landmark_center_px=_readonly(l_center),
            landmark_corners_px=_readonly(l_corners),
            landmark_visible=_readonly(l_visible, np.bool_),
            marker_plane_to_image=_readonly(plane_to_image(p, cfg.marker_height_m)),
        )

    # ------------------------------------------------------------------ lens
    def _ideal_canvas(self, world_to_image: FloatArray) -> tuple[FloatArray, tuple[int, int]]:
        """The projection and size of the ideal (undistorted) canvas the scene is drawn on."""
        cfg = self._config
        if cfg.lens is None:
            return world_to_image, (cfg.width_px, cfg.height_px)
        _, _, offset, size = self._lens_maps()
        shift = np.array([[1.0, 0.0, offset[0]], [0.0, 1.0, offset[1]], [0.0, 0.0, 1.0]])
        return shift @ world_to_image, size

    def _lens_maps(self) -> tuple[F32Array, F32Array, FloatArray, tuple[int, int]]:
        """``cv2.remap`` maps (distorted pixel -> padded ideal canvas), the padding, canvas size."""
        if self._lens_map is not None:
            return self._lens_map
        cfg = self._config
        assert cfg.lens is not None
        w, h = cfg.width_px, cfg.height_px
        uu, vv = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        ideal = cfg.lens.undistort_points(np.stack([uu, vv], axis=-1))
        ideal = np.where(np.isfinite(ideal), ideal, 0.0)
        # pad by what the lens sees outside the ideal frame (at most one image size a side)
        lo = np.floor(ideal.reshape(-1, 2).min(axis=0)) - 2.0
        hi = np.ceil(ideal.reshape(-1, 2).max(axis=0)) + 2.0
        pad_lo = np.clip(-lo, 0.0, [w, h])
        pad_hi = np.clip(hi - [w - 1, h - 1], 0.0, [w, h])
        size = (int(w + pad_lo[0] + pad_hi[0]), int(h + pad_lo[1] + pad_hi[1]))
        shifted = ideal + pad_lo
        map_u = np.ascontiguousarray(shifted[..., 0], dtype=np.float32)
        map_v = np.ascontiguousarray(shifted[..., 1], dtype=np.float32)
        self._lens_map = (map_u, map_v, pad_lo, size)
        return self._lens_map

    def _distort(self, canvas: F32Array) -> F32Array:
        if self._config.lens is None:
            return canvas
        map_u, map_v, _, _ = self._lens_maps()
        out: F32Array = self._cv2.remap(
            canvas, map_u, map_v, self._cv2.INTER_LINEAR, borderMode=self._cv2.BORDER_REPLICATE
        )
        return out

    # ------------------------------------------------------------------ ChArUco board
    def render_board(
        self,
        world_to_image: ArrayLike,
        board: BoardSpec,
        rng: np.random.Generator,
        *,
        texels_per_square: int = 40,
    ) -> tuple[NDArray[np.uint8], FloatArray, NDArray[np.bool_]]:
        """A frame of a ChArUco board lying on the floor, for lens-calibration tests.

        The board lies face up on the floor ``z = 0`` with its top-left outer corner at the ground
        origin, its columns along ground x and its rows along ground -y (the board's own frame of
        :meth:`BoardSpec.corners_m`, x along the columns and y along the rows, is left-handed seen
        from above), with a white margin of half a square around it. Drawn over the floor and through the renderer's lens and
        camera effects like every other frame.

        Parameters
        ----------
        world_to_image : array_like, shape (3, 4)
            Camera projection, metres to (ideal) pixels.
        board : BoardSpec
        rng : numpy.random.Generator
            Sensor noise.
        texels_per_square : int
            Resolution of the board's canonical image.

        Returns
        -------
        image : ndarray, shape (H, W), uint8
        corners_px : ndarray, shape (n_corners, 2)
            True image positions of the inner corners by ChArUco id (distorted by the lens) [px].
        visible : ndarray, shape (n_corners,), bool
            The corner is in front of the camera and inside the image.
        """
        cfg = self._config
        p = _projection(world_to_image)
        s = int(texels_per_square)
        margin = s // 2
        size = (board.cols * s + 2 * margin, board.rows * s + 2 * margin)
        bits = board.opencv_board().generateImage(size, marginSize=margin, borderBits=1)
        value = (_PRINT_BLACK + (_PRINT_WHITE - _PRINT_BLACK) / 255.0 * bits).astype(np.float32)
        patch = np.ascontiguousarray(np.stack([value, np.ones_like(value)]), dtype=np.float32)
        t = board.square_m / s
        texel_to_board = np.array(
            [[t, 0.0, (0.5 - margin) * t], [0.0, -t, -(0.5 - margin) * t], [0.0, 0.0, 1.0]]
        )
        p_ideal, csize = self._ideal_canvas(p)
        canvas = self._background_for(p_ideal, csize).copy()
        self._composite(canvas, patch, plane_to_image(p_ideal, 0.0) @ texel_to_board)
        image = self._camera_effects(self._distort(canvas), rng)
        xy = board.corners_m()
        pts3 = np.column_stack([xy[:, 0], -xy[:, 1], np.zeros(len(xy))])
        corners = project_points(p, pts3)
        if cfg.lens is not None:
            corners = cfg.lens.distort_points(corners)
        visible = (_depth_m(p, pts3) > _NEAR_M) & np.all(
            (corners >= -0.5) & (corners <= [cfg.width_px - 0.5, cfg.height_px - 0.5]), axis=-1
        )
        return image, corners, visible

    def _draw_body(self, canvas: F32Array, world_to_image: FloatArray, x: float, y: float) -> None:
        """The robot's cylinder silhouette (floor to top plate), convex hull of both rims."""
        cfg = self._config
        if cfg.marker_height_m <= 0:
            return
        a = np.linspace(0.0, 2.0 * np.pi, 48, endpoint=False)
        ring = np.column_stack(
            [x + cfg.body_radius_m * np.cos(a), y + cfg.body_radius_m * np.sin(a)]
        )
        pts = np.concatenate(
            [
                np.column_stack([ring, np.zeros(len(a))]),
                np.column_stack([ring, np.full(len(a), cfg.marker_height_m)]),
            ]
        )
        if not np.all(_depth_m(world_to_image, pts) > _NEAR_M):
            return
        px = project_points(world_to_image, pts)
        hull = self._cv2.convexHull(px.astype(np.float32)).reshape(-1, 2).astype(np.float64)
        self._fill_polygon(canvas, hull, value=_BODY_SIDE)

    def _camera_effects(self, canvas: F32Array, rng: np.random.Generator) -> NDArray[np.uint8]:
        cv2 = self._cv2
        cfg = self._config
        seed = int(rng.integers(0, 2**31 - 1))
        if cfg.blur_px > 0:
            canvas = cv2.GaussianBlur(canvas, (0, 0), cfg.blur_px)
        if cfg.noise_sigma > 0:
            noise = np.empty_like(canvas)
            cv2.setRNGSeed(seed)
            cv2.randn(noise, 0.0, cfg.noise_sigma)
            image = cv2.addWeighted(canvas, cfg.exposure, noise, 1.0, 0.0, dtype=cv2.CV_8U)
        else:
            image = cv2.convertScaleAbs(canvas, alpha=cfg.exposure)
        if cfg.jpeg_quality < 100:
            ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(cfg.jpeg_quality)])
            if not ok:  # pragma: no cover - OpenCV always encodes a valid 8-bit image
                raise RuntimeError("cv2.imencode failed on a rendered frame")
            image = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
        out: NDArray[np.uint8] = image
        return out


def _patch_to_plane(n: int, texel_m: float, x: float, y: float, yaw: float) -> FloatArray:
    """Canonical n x n patch texels to plane metres, patch centred at (x, y), its up axis along yaw.

    Texel ``(i, j)`` (column, row) sits at ``a = (i - c) texel_m`` to the right and
    ``b = (c - j) texel_m`` forward of the centre, ``c = (n - 1) / 2``; right is
    ``(sin yaw, -cos yaw)`` and forward ``(cos yaw, sin yaw)``, so the patch reads upright seen from
    above (z up).
    """
    c = (n - 1) / 2.0
    canon = np.array([[texel_m, 0.0, -c * texel_m], [0.0, -texel_m, c * texel_m], [0.0, 0.0, 1.0]])
    sy, cy = np.sin(yaw), np.cos(yaw)
    place = np.array([[sy, cy, x], [-cy, sy, y], [0.0, 0.0, 1.0]])
    out: FloatArray = place @ canon
    return out


CLUTTER_KINDS = ("noise", "blocks", "glyphs", "checkers", "text")


def render_clutter(
    width_px: int, height_px: int, kind: str, rng: np.random.Generator
) -> NDArray[np.uint8]:
    """A grayscale frame with no markers but much that looks like them, for false-id tests.

    Parameters
    ----------
    width_px, height_px : int
        Frame size [px].
    kind : {"noise", "blocks", "glyphs", "checkers", "text"}
        ``noise``: smooth random texture at a random scale; ``blocks``: random black/white squares
        of a random size, warped; ``glyphs``: printed-symbol-like squares (a black border around a
        random black/white grid of 3-7 cells a side, 20-90 px, rotated and tilted, on a light
        background: the most marker-like clutter there is); ``checkers``: checkerboard patches;
        ``text``: lines of random characters in several fonts and sizes, and filled blobs.
    rng : numpy.random.Generator

    Returns
    -------
    ndarray, shape (H, W), uint8
        Blurred (0.7 px) with sensor noise (2 grey levels).
    """
    cv2 = require_cv2()
    w, h = int(width_px), int(height_px)
    if kind == "noise":
        noise = rng.normal(128, 60, (h, w)).astype(np.float32)
        noise = cv2.GaussianBlur(noise, (0, 0), rng.uniform(1, 30))
        img = cv2.normalize(noise, None, 0, 255, cv2.NORM_MINMAX).astype(np.float32)
    elif kind == "blocks":
        cell = int(rng.integers(8, 80))
        blocks = (rng.random((h // cell + 2, w // cell + 2)) > 0.5) * 200.0 + 25.0
        img = np.kron(blocks, np.ones((cell, cell)))[:h, :w].astype(np.float32)
        m = np.eye(3)
        m[:2] += rng.normal(0, 0.05, (2, 3))
        m[2, :2] = rng.normal(0, 1e-4, 2)
        img = cv2.warpPerspective(img, m, (w, h), borderMode=cv2.BORDER_REFLECT)
    else:
        paper_grey = float(rng.uniform(150, 230))
        img = np.full((h, w), paper_grey, dtype=np.uint8 if kind == "text" else np.float32)
        n_items = {"glyphs": 40, "checkers": 12, "text": 30}.get(kind)
        if n_items is None:
            raise ConfigError(f"kind must be one of {', '.join(CLUTTER_KINDS)}, got {kind!r}")
        for _ in range(n_items):
            cx, cy = rng.uniform(0, w), rng.uniform(0, h)
            if kind == "text":
                if rng.random() < 0.3:
                    axes = (int(rng.integers(3, 30)), int(rng.integers(3, 30)))
                    cv2.ellipse(
                        img,
                        (int(cx), int(cy)),
                        axes,
                        float(rng.uniform(0, 180)),
                        0,
                        360,
                        float(rng.uniform(0, 60)),
                        -1,
                        cv2.LINE_AA,
                    )
                    continue
                chars = "ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789#%&@$"
                text = "".join(rng.choice(list(chars), int(rng.integers(3, 12))))
                font = int(rng.choice([0, 1, 2, 3, 4, 6, 7]))
                cv2.putText(
                    img,
                    text,
                    (int(cx), int(cy)),
                    font,
                    float(rng.uniform(0.6, 3.0)),
                    float(rng.uniform(0, 60)),
                    int(rng.integers(1, 6)),
                    cv2.LINE_AA,
                )
                continue
            if kind == "glyphs":
                cells = int(rng.integers(3, 8))
                grid = (rng.random((cells + 2, cells + 2)) > 0.5).astype(np.float32)
                grid[0, :] = grid[-1, :] = grid[:, 0] = grid[:, -1] = 0.0
                side = float(rng.uniform(20, 90))
                quiet = 1
            else:
                cells = int(rng.integers(3, 9))
                ii, jj = np.meshgrid(np.arange(cells), np.arange(int(rng.integers(3, 9))))
                grid = ((ii + jj) % 2).astype(np.float32)
                side = float(rng.uniform(60, 260))
                quiet = 0
            texels = 10
            patch = np.kron(grid, np.ones((texels, texels), np.float32))
            if quiet:
                patch = cv2.copyMakeBorder(patch, texels, texels, texels, texels, 0, value=1.0)
            ph, pw = patch.shape
            scale = side / max(ph, pw)
            a = rng.uniform(0, 2 * np.pi)
            rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]) * scale
            rot = rot @ (np.eye(2) + rng.normal(0, 0.12, (2, 2)))
            m = np.zeros((3, 3))
            m[:2, :2] = rot
            m[:2, 2] = [cx, cy] - rot @ [pw / 2.0, ph / 2.0]
            m[2] = [*rng.normal(0, 2e-4 / max(scale, 1e-3), 2), 1.0]
            ink, paper = float(rng.uniform(10, 50)), float(rng.uniform(200, 245))
            value = cv2.warpPerspective(patch * (paper - ink) + ink, m, (w, h))
            mask = cv2.warpPerspective(np.ones_like(patch), m, (w, h))
            img = img * (1.0 - mask) + value
    img = cv2.GaussianBlur(img.astype(np.float32), (0, 0), 0.7)
    noise = np.empty_like(img)
    cv2.randn(noise, 0.0, 2.0)
    out: NDArray[np.uint8] = cv2.convertScaleAbs(img + noise)
    return out
