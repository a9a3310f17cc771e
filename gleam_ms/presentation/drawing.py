"""Image composition for videos and pictures of ``GLEAM-Explore-v0``: batched torch, no simulator imports.

Everything works on batches of uint8 RGB images ``(B, H, W, 3)`` on any torch device, so the same code
composes one CPU frame or the frames of thousands of GPU envs. The pieces:

* :class:`TopDownView`: the mapping between world xy (metres) and pixels of an axis-aligned top-down
  image (image right = world +x, image up = world +y). The bird's-eye render and the global-map panel
  share one view per env, so the two pictures line up pixel for pixel.
* colouring: :func:`map_codes_to_rgb` (UNKNOWN / FREE / OCCUPIED / FRONTIER),
  :func:`depth_to_rgb` (int16 millimetres to matplotlib's viridis ramp).
* drawing: :func:`stamp_points`, :func:`draw_polylines`, :func:`draw_markers` (discs, rings, crosses,
  heading ticks), batched and vectorised (no Python loop over pixels).
* :func:`text_image` (Pillow, bundled with matplotlib, writing in a font matplotlib ships) for titles and
  numbers, and :func:`compose_frame`, the fixed layout of one video frame.

Pixel convention: pixel ``(row v, column u)`` covers continuous image coordinates ``[u, u+1) x [v, v+1)``;
:meth:`TopDownView.world_to_pixel` returns continuous ``(u, v)``, so ``floor`` gives the pixel index.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Optional, Sequence, Union

import matplotlib
import numpy as np
import torch
import torch.nn.functional as F

from gleam_ms.core.constants import FREE, FRONTIER, OCCUPIED, UNKNOWN

__all__ = [
    "COLORS",
    "MAP_PALETTE",
    "TopDownView",
    "DEPTH_COLORMAP",
    "TEXT_FONT",
    "ceiling_clip_height",
    "compose_frame",
    "depth_to_rgb",
    "draw_markers",
    "draw_polylines",
    "ego_map_image",
    "fit_image",
    "map_codes_to_rgb",
    "map_in_view",
    "map_view_index",
    "label_panel",
    "pad_polylines",
    "stamp_points",
    "text_image",
    "grid_to_image",
]

Color = Sequence[int]

COLORS: dict[str, tuple[int, int, int]] = {
    "background": (24, 26, 30),
    "header": (16, 18, 22),
    "text": (235, 235, 235),
    "text_dim": (160, 165, 175),
    "trajectory": (30, 144, 255),
    "path": (0, 200, 120),
    "goal": (255, 0, 200),
    "agent": (230, 30, 30),
    "start": (255, 200, 0),
}
"""Overlay colours (RGB uint8)."""

MAP_PALETTE = torch.tensor(
    [
        (58, 60, 66),     # UNKNOWN: dark grey
        (236, 234, 226),  # FREE: off-white
        (20, 22, 26),     # OCCUPIED: near black
        (255, 140, 0),    # FRONTIER: orange
    ],
    dtype=torch.uint8,
)
"""Row ``k`` is the colour of map code ``k`` (UNKNOWN=0, FREE=1, OCCUPIED=2, FRONTIER=3); paths and trajectories
are drawn over the coloured map in :data:`COLORS`."""
assert (UNKNOWN, FREE, OCCUPIED, FRONTIER) == (0, 1, 2, 3)

DEPTH_COLORMAP = "viridis"
"""The matplotlib colour map of depth images: perceptual, near = dark purple, far = yellow."""

_LUT_CACHE: dict[str, torch.Tensor] = {}


def _depth_lut(device: torch.device) -> torch.Tensor:
    """(256, 3) uint8 colours of :data:`DEPTH_COLORMAP`, one per depth step (cached per device)."""
    key = str(device)
    if key not in _LUT_CACHE:
        rgba = matplotlib.colormaps[DEPTH_COLORMAP](np.linspace(0.0, 1.0, 256))
        _LUT_CACHE[key] = torch.from_numpy((rgba[:, :3] * 255.0).round().astype(np.uint8)).to(device)
    return _LUT_CACHE[key]


# ----------------------------------------------------------------------------------------------- geometry
@dataclass
class TopDownView:
    """World <-> pixel mapping of axis-aligned top-down images, one view per env.

    Image right is world +x, image up is world +y; the image centre is at ``centre_xy`` and the image
    spans ``2 * half_height_m`` metres vertically (square pixels), like an orthographic camera looking
    straight down with ``half_height_m`` as its orthographic scale.
    """

    centre_xy: torch.Tensor
    """(B, 2) world xy of the image centre, metres."""
    half_height_m: torch.Tensor
    """(B,) half the world height covered by the image, metres."""
    width: int
    height: int

    @property
    def metres_per_pixel(self) -> torch.Tensor:
        """(B,) edge of one pixel in metres."""
        return 2.0 * self.half_height_m / self.height

    def world_to_pixel(self, xy: torch.Tensor) -> torch.Tensor:
        """Continuous pixel coordinates ``(u, v)`` (B, ..., 2) of world points ``xy`` (B, ..., 2)."""
        extra = (1,) * (xy.dim() - 2)
        mpp = self.metres_per_pixel.to(xy.device, torch.float32).view(-1, *extra)
        centre = self.centre_xy.to(xy.device, torch.float32).view(-1, *extra, 2)
        u = (xy[..., 0] - centre[..., 0]) / mpp + self.width / 2.0
        v = self.height / 2.0 - (xy[..., 1] - centre[..., 1]) / mpp
        return torch.stack([u, v], -1)

    def pixel_to_world(self, uv: torch.Tensor) -> torch.Tensor:
        """World xy (B, ..., 2) of continuous pixel coordinates ``uv`` (B, ..., 2) (inverse of world_to_pixel)."""
        extra = (1,) * (uv.dim() - 2)
        mpp = self.metres_per_pixel.to(uv.device, torch.float32).view(-1, *extra)
        centre = self.centre_xy.to(uv.device, torch.float32).view(-1, *extra, 2)
        x = centre[..., 0] + (uv[..., 0] - self.width / 2.0) * mpp
        y = centre[..., 1] + (self.height / 2.0 - uv[..., 1]) * mpp
        return torch.stack([x, y], -1)

    def pixel_centres_world(self, device: Union[torch.device, str, None] = None) -> torch.Tensor:
        """(B, height, width, 2) world xy of every pixel centre."""
        device = device if device is not None else self.centre_xy.device
        v, u = torch.meshgrid(torch.arange(self.height, device=device, dtype=torch.float32) + 0.5,
                              torch.arange(self.width, device=device, dtype=torch.float32) + 0.5, indexing="ij")
        uv = torch.stack([u, v], -1).expand(self.centre_xy.shape[0], self.height, self.width, 2)
        return self.pixel_to_world(uv)

    @staticmethod
    def fit(bounds_min_xy: torch.Tensor, bounds_max_xy: torch.Tensor, width: int, height: int,
            margin: float = 0.04) -> "TopDownView":
        """Views that show the boxes ``[min, max]`` (B, 2) whole, centred, with a relative ``margin``."""
        centre = (bounds_min_xy + bounds_max_xy) / 2
        half = (bounds_max_xy - bounds_min_xy) / 2
        half_h = torch.maximum(half[:, 1], half[:, 0] * height / width) * (1.0 + margin)
        return TopDownView(centre.float(), half_h.float(), int(width), int(height))


def ceiling_clip_height(boxes: np.ndarray, box_kinds: Sequence[str], bounds: np.ndarray,
                        metadata: Optional[dict] = None) -> float:
    """Height (m) for the clip plane of a bird's-eye camera that hides a scene's ceiling.

    The plane goes halfway into the lowest ceiling slab: the slab's upper face is clipped, its lower face
    faces away from a camera above it and is culled (SAPIEN renders front faces only), while walls that
    end at the ceiling's underside keep their top faces. Without ceiling boxes, the ``ceiling_height_m``
    metadata (plus 1 cm) is used, and otherwise the top of the scene (nothing is clipped).
    """
    kinds = np.asarray(list(box_kinds))
    boxes = np.asarray(boxes, np.float64).reshape(-1, 6)
    if len(kinds) == len(boxes) and len(boxes) and (kinds == "ceiling").any():
        ceil = boxes[kinds == "ceiling"]
        bottom = ceil[:, 2] - ceil[:, 5]
        k = int(np.argmin(bottom))
        return float(bottom[k] + min(ceil[k, 5], 0.05))
    if metadata and "ceiling_height_m" in metadata:
        return float(metadata["ceiling_height_m"]) + 0.01
    return float(np.asarray(bounds)[1, 2]) + 0.01


# ----------------------------------------------------------------------------------------------- colouring
_PACKED_CACHE: dict = {}


def _packed_palette(palette: torch.Tensor, device: torch.device) -> torch.Tensor:
    """(K,) int32 on ``device``: each RGB palette row packed with a zero alpha byte (one gather per pixel)."""
    key = (palette.data_ptr(), tuple(palette.shape), str(device))
    if key not in _PACKED_CACHE:
        if len(_PACKED_CACHE) > 64:
            _PACKED_CACHE.clear()
        rgba = torch.zeros(len(palette), 4, dtype=torch.uint8)
        rgba[:, :3] = palette.cpu()
        _PACKED_CACHE[key] = rgba.view(torch.int32).reshape(-1).to(device)
    return _PACKED_CACHE[key]


def map_codes_to_rgb(codes: torch.Tensor, palette: Optional[torch.Tensor] = None) -> torch.Tensor:
    """Colour map codes (any shape, values indexing ``palette``, default :data:`MAP_PALETTE`) -> (..., 3) uint8.

    The result is a strided view (an RGBA buffer without its alpha byte); all drawing functions accept it.
    """
    packed = _packed_palette(MAP_PALETTE if palette is None else palette, codes.device)
    rgba = packed[codes.long().clamp(0, len(packed) - 1)].view(torch.uint8)
    return rgba.view(*codes.shape, 4)[..., :3]


def depth_to_rgb(depth: torch.Tensor, max_depth_m: float = 8.0, millimetres: bool = True,
                 stride: int = 1) -> torch.Tensor:
    """Colour depth images (B, H, W) or (B, H, W, 1) -> (B, H / stride, W / stride, 3) uint8; no return (0) is black.

    ``stride`` > 1 keeps every stride-th pixel first (cheap thumbnails).
    """
    if depth.dim() == 4:
        depth = depth[..., 0]
    if stride > 1:
        depth = depth[:, stride // 2::stride, stride // 2::stride]
    d = depth.float() / (1000.0 if millimetres else 1.0)
    idx = (d / max_depth_m * 255.0).clamp(0, 255).round().long()
    rgb = _depth_lut(depth.device)[idx]
    return torch.where((d > 0)[..., None], rgb, torch.zeros_like(rgb))


def grid_to_image(grid: torch.Tensor) -> torch.Tensor:
    """A (B, X, Y, ...) grid indexed [i along +x, j along +y] -> (B, Y, X, ...) image with +y up."""
    return grid.transpose(1, 2).flip(1)


def map_view_index(map_shape: tuple[int, int], origin_xy: torch.Tensor, cell_size_m: float,
                   view: TopDownView) -> torch.Tensor:
    """(B, h * w) long: flat index of the global-map cell under each pixel centre of ``view``, ``X * Y`` when outside.

    Depends only on the map's placement and the view, so callers can cache it for a whole episode.
    """
    nx, ny = int(map_shape[0]), int(map_shape[1])
    b = origin_xy.shape[0]
    world = view.pixel_centres_world(origin_xy.device)
    cell = torch.floor((world - origin_xy.to(torch.float32).view(b, 1, 1, 2)) / cell_size_m).long()
    i, j = cell[..., 0], cell[..., 1]
    inside = (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
    flat = torch.where(inside, i * ny + j, torch.full_like(i, nx * ny))
    return flat.view(b, -1)


def map_in_view(codes: torch.Tensor, origin_xy: torch.Tensor, cell_size_m: float, view: TopDownView,
                outside: int = UNKNOWN, index: Optional[torch.Tensor] = None) -> torch.Tensor:
    """Sample the global maps ``codes`` (B, X, Y) at the pixel centres of ``view`` -> (B, h, w) codes.

    Nearest cell (the cell containing the pixel centre); pixels outside the map read ``outside``. ``index``
    is a cached :func:`map_view_index`.
    """
    b, nx, ny = codes.shape
    if index is None:
        index = map_view_index((nx, ny), origin_xy.to(codes.device), cell_size_m, view)
    padded = torch.cat([codes.reshape(b, nx * ny), torch.full((b, 1), outside, dtype=codes.dtype,
                                                              device=codes.device)], 1)
    return torch.gather(padded, 1, index.to(codes.device)).view(b, view.height, view.width)


def ego_map_image(ego: torch.Tensor) -> torch.Tensor:
    """Egocentric maps (B, S, S) (row = forward, column = left) -> (B, S, S) with forward up, left on the left."""
    return ego.flip(1).flip(2)


# ----------------------------------------------------------------------------------------------- drawing
@functools.lru_cache(maxsize=32)
def _disc_offsets(radius: float, ring: float = 0.0) -> tuple[tuple[int, int], ...]:
    r = max(float(radius), 0.0)
    n = int(math.ceil(r))
    offs = []
    for dy in range(-n, n + 1):
        for dx in range(-n, n + 1):
            d = math.hypot(dx, dy)
            if d <= r + 1e-6 and (ring <= 0 or d >= r - ring):
                offs.append((dx, dy))
    return tuple(offs) or ((0, 0),)


def stamp_points(img: torch.Tensor, env_idx: torch.Tensor, uv: torch.Tensor, color: Color,
                 radius: float = 0.0, ring: float = 0.0) -> torch.Tensor:
    """Paint discs (or rings of width ``ring``) of ``radius`` px at pixel points ``uv`` (N, 2) of images ``env_idx``.

    ``img`` (B, H, W, 3) uint8 is modified in place and returned; points off the image are clipped away.
    """
    if uv.numel() == 0:
        return img
    b, h, w, _ = img.shape
    offs = torch.tensor(_disc_offsets(float(radius), float(ring)), dtype=torch.long, device=img.device)
    base = torch.floor(uv.to(img.device, torch.float32)).long()
    px = base[:, None, 0] + offs[None, :, 0]
    py = base[:, None, 1] + offs[None, :, 1]
    ok = (px >= 0) & (px < w) & (py >= 0) & (py < h)
    e = env_idx.to(img.device).long()[:, None].expand_as(px)
    img[e[ok], py[ok], px[ok]] = torch.tensor(list(color), dtype=torch.uint8, device=img.device)
    return img


def pad_polylines(lines: Sequence[Optional[np.ndarray]], device: Union[torch.device, str] = "cpu"
                  ) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-env point lists (each (L_b, 2) or None) -> padded (B, Lmax, 2) float tensor and (B,) lengths."""
    lengths = [0 if p is None else len(p) for p in lines]
    lmax = max(lengths + [1])
    out = np.zeros((len(lines), lmax, 2), np.float32)
    for k, p in enumerate(lines):
        if lengths[k]:
            out[k, :lengths[k]] = p
    return torch.from_numpy(out).to(device), torch.tensor(lengths, dtype=torch.long, device=device)


def draw_polylines(img: torch.Tensor, uv: torch.Tensor, lengths: torch.Tensor, color: Color,
                   thickness: float = 1.0, spacing_px: float = 0.5) -> torch.Tensor:
    """Draw the polylines ``uv`` (B, L, 2) pixel points (the first ``lengths[b]`` of each) into ``img`` in place.

    Segments are sampled every ``spacing_px`` pixels and each sample stamps a disc of radius ``thickness / 2``.
    A polyline of one point draws a dot.
    """
    b, l, _ = uv.shape
    if l == 0:
        return img
    device = img.device
    uv = uv.to(device, torch.float32)
    lengths = lengths.to(device)
    idx = torch.arange(l, device=device)
    radius = max(thickness / 2.0 - 0.5, 0.0)
    # single points
    single = lengths == 1
    if single.any():
        envs = torch.nonzero(single).reshape(-1)
        stamp_points(img, envs, uv[envs, 0], color, radius)
    if l < 2:
        return img
    seg_valid = idx[None, :-1] < (lengths[:, None] - 1)  # (B, L-1)
    env_of_seg = torch.arange(b, device=device)[:, None].expand(b, l - 1)[seg_valid]
    p0 = uv[:, :-1][seg_valid]
    p1 = uv[:, 1:][seg_valid]
    if p0.shape[0] == 0:
        return img
    seg_len = (p1 - p0).norm(dim=-1)
    n = (seg_len / spacing_px).ceil().long().clamp(min=1) + 1
    seg_id = torch.repeat_interleave(torch.arange(len(n), device=device), n)
    starts = torch.cumsum(n, 0) - n
    t = (torch.arange(int(n.sum()), device=device) - starts[seg_id]).float() / (n[seg_id] - 1).clamp(min=1).float()
    pts = p0[seg_id] + t[:, None] * (p1 - p0)[seg_id]
    return stamp_points(img, env_of_seg[seg_id], pts, color, radius)


def draw_markers(img: torch.Tensor, uv: torch.Tensor, color: Color, radius: float, kind: str = "disc",
                 mask: Optional[torch.Tensor] = None, heading: Optional[torch.Tensor] = None,
                 outline: Optional[Color] = (0, 0, 0)) -> torch.Tensor:
    """One marker per image at pixel ``uv`` (B, 2): ``"disc"``, ``"ring"`` or ``"cross"``.

    ``heading`` (B,) radians (world frame, 0 = +x, counter-clockwise) adds a tick from the centre; ``mask``
    (B,) bool limits the images drawn into.
    """
    b = img.shape[0]
    envs = torch.arange(b, device=img.device)
    if mask is not None:
        envs = envs[mask.to(img.device)]
    if envs.numel() == 0:
        return img
    uv = uv.to(img.device, torch.float32)[envs]
    if kind == "disc":
        if outline is not None:
            stamp_points(img, envs, uv, outline, radius + 1.0)
        stamp_points(img, envs, uv, color, radius)
    elif kind == "ring":
        if outline is not None:
            stamp_points(img, envs, uv, outline, radius + 1.0, ring=3.0)
        stamp_points(img, envs, uv, color, radius, ring=2.0)
    elif kind == "cross":
        r = float(radius) / math.sqrt(2.0)
        for d in (torch.tensor([r, r], device=img.device), torch.tensor([r, -r], device=img.device)):
            seg = torch.stack([uv - d, uv + d], 1)
            if outline is not None:
                _draw_segments_for(img, envs, seg, outline, thickness=5.0)
            _draw_segments_for(img, envs, seg, color, thickness=3.0)
    else:
        raise ValueError(f"unknown marker kind {kind!r}")
    if heading is not None:
        h = heading.to(img.device, torch.float32)[envs]
        tip = uv + torch.stack([torch.cos(h), -torch.sin(h)], -1) * (radius * 2.2)
        seg = torch.stack([uv, tip], 1)
        _draw_segments_for(img, envs, seg, outline or (0, 0, 0), thickness=3.0)
        _draw_segments_for(img, envs, seg, (255, 255, 255), thickness=1.0)
    return img


def _draw_segments_for(img: torch.Tensor, envs: torch.Tensor, seg: torch.Tensor, color: Color,
                       thickness: float) -> None:
    """Draw one segment ``seg`` (n, 2, 2) into each image ``envs`` (n,)."""
    p0, p1 = seg[:, 0], seg[:, 1]
    seg_len = (p1 - p0).norm(dim=-1)
    n = (seg_len / 0.5).ceil().long().clamp(min=1) + 1
    seg_id = torch.repeat_interleave(torch.arange(len(n), device=img.device), n)
    starts = torch.cumsum(n, 0) - n
    t = (torch.arange(int(n.sum()), device=img.device) - starts[seg_id]).float() / (n[seg_id] - 1).clamp(min=1).float()
    pts = p0[seg_id] + t[:, None] * (p1 - p0)[seg_id]
    stamp_points(img, envs[seg_id], pts, color, max(thickness / 2.0 - 0.5, 0.0))


# ----------------------------------------------------------------------------------------------- layout
def fit_image(img: torch.Tensor, height: int, width: int, mode: str = "nearest",
              background: Color = COLORS["background"]) -> torch.Tensor:
    """Resize (B, h, w, 3) uint8 images to fit (height, width) keeping the aspect ratio, letterboxed.

    Returns ``img`` itself when it already has that size. Integer enlargements repeat pixels; ``mode="area"``
    averages when shrinking, otherwise nearest neighbour.
    """
    b, h, w, _ = img.shape
    if (h, w) == (height, width):
        return img
    scale = min(height / h, width / w)
    nh, nw = max(1, int(round(h * scale))), max(1, int(round(w * scale)))
    if scale >= 1 and float(scale).is_integer():
        k = int(scale)
        x = img.repeat_interleave(k, dim=1).repeat_interleave(k, dim=2)
    elif mode == "area" and nh <= h and nw <= w and h % nh == 0 and w % nw == 0:
        x = img.view(b, nh, h // nh, nw, w // nw, 3).float().mean((2, 4)).round().to(torch.uint8)
    else:
        x = F.interpolate(img.permute(0, 3, 1, 2).float(), size=(nh, nw), mode="nearest")
        x = x.to(torch.uint8).permute(0, 2, 3, 1)
    if (nh, nw) == (height, width):
        return x.contiguous()
    out = torch.empty((b, height, width, 3), dtype=torch.uint8, device=img.device)
    out[:] = torch.tensor(list(background), dtype=torch.uint8, device=img.device)
    top, left = (height - nh) // 2, (width - nw) // 2
    out[:, top:top + nh, left:left + nw] = x
    return out


TEXT_FONT = "DejaVu Sans Mono"
"""The font of titles and labels: monospaced, so numbers that change from frame to frame keep the text after them
in place; matplotlib ships it, so no font is looked up outside the installed packages."""


@functools.lru_cache(maxsize=8)
def _font(size: int):
    from matplotlib import font_manager
    from PIL import ImageFont

    path = font_manager.findfont(font_manager.FontProperties(family=TEXT_FONT))
    return ImageFont.truetype(path, size=size)


def text_image(texts: Sequence[Sequence[tuple[str, Color]]], height: int, width: int,
               font_size: Optional[int] = None, background: Color = COLORS["header"],
               device: Union[torch.device, str] = "cpu", padding: int = 8) -> torch.Tensor:
    """Render one strip of text per image -> (B, height, width, 3) uint8.

    ``texts[b]`` is a list of ``(string, colour)`` runs written left to right on one line, vertically centred.
    """
    from PIL import Image, ImageDraw

    size = font_size or max(10, int(height * 0.55))
    font = _font(size)
    out = np.empty((len(texts), height, width, 3), np.uint8)
    for k, runs in enumerate(texts):
        canvas = Image.new("RGB", (width, height), tuple(int(c) for c in background))
        draw = ImageDraw.Draw(canvas)
        x = padding
        for text, color in runs:
            bbox = draw.textbbox((0, 0), text, font=font)
            y = (height - (bbox[3] - bbox[1])) // 2 - bbox[1]
            draw.text((x, y), text, fill=tuple(int(c) for c in color), font=font)
            x += bbox[2] - bbox[0] + size // 2
        out[k] = np.asarray(canvas)
    return torch.from_numpy(out).to(device)


@functools.lru_cache(maxsize=64)
def _label_strip(label: str, font_size: int, max_h: int, max_w: int) -> tuple[torch.Tensor, torch.Tensor]:
    strip_h = min(max_h, font_size + 6)
    strip_w = min(max_w, int(font_size * 0.62 * len(label)) + 10)
    strip = text_image([[(label, COLORS["text"])]], strip_h, strip_w, font_size=font_size, background=(0, 0, 0),
                       padding=4)[0]
    return strip, strip.float().mean(-1, keepdim=True) > 100


def label_panel(panel: torch.Tensor, label: str, font_size: int = 14) -> torch.Tensor:
    """Write ``label`` on a darkened box in the top-left corner of every image of ``panel`` (in place, returned)."""
    b, h, w, _ = panel.shape
    strip, bright = _label_strip(label, int(font_size), h, w)
    sh, sw = strip.shape[:2]
    strip, bright = strip.to(panel.device), bright.to(panel.device)
    region = panel[:, :sh, :sw]
    dark = (region.float() * 0.35).to(torch.uint8)
    panel[:, :sh, :sw] = torch.where(bright, strip, dark)
    return panel


def compose_frame(birdseye: torch.Tensor, map_panel: torch.Tensor, ego_panel: torch.Tensor,
                  depth_panels: Sequence[torch.Tensor], header: torch.Tensor,
                  depth_labels: Sequence[str] = ("front", "left", "back", "right")) -> torch.Tensor:
    """The fixed frame layout; S is the bird's-eye edge (its height).

    ::

        +------------------------------------------------------------+
        | header: scene, keyframe, coverage ...                      |
        +-------------------+-------------------+----------+---------+
        |                   |                   |   ego map (S/2)    |
        |  bird's-eye  S x S|  global map S x S +----------+---------+
        |                   |                   | depth 0  | depth 90|
        |                   |                   +----------+---------+
        |                   |                   | depth180 | depth270|
        +-------------------+-------------------+----------+---------+

    Returns (B, header_h + S, 2 S + S/2, 3) uint8; the inputs are not modified.
    """
    b, s, sw, _ = birdseye.shape
    half, quarter = s // 2, s // 4
    device = birdseye.device
    head = header.to(device)
    hh = head.shape[1]
    width = sw + sw + 2 * quarter
    if head.shape[2] != width:
        head = fit_image(head, hh, width)
    out = torch.empty((b, hh + s, width, 3), dtype=torch.uint8, device=device)
    out[:, :hh] = head
    body = out[:, hh:]
    body[:, :, :sw] = birdseye
    body[:, :, sw:2 * sw] = fit_image(map_panel.to(device), s, sw)
    right = body[:, :, 2 * sw:]
    right[:] = torch.tensor(COLORS["background"], dtype=torch.uint8, device=device)
    right[:, :half] = fit_image(ego_panel.to(device), half, 2 * quarter)
    for k in range(4):
        r, c = divmod(k, 2)
        top, left = half + r * quarter, c * quarter
        if k < len(depth_panels):
            tile = fit_image(depth_panels[k].to(device), quarter, quarter, mode="area").clone()
            if k < len(depth_labels):
                label_panel(tile, depth_labels[k], font_size=max(9, quarter // 10))
            right[:, top:top + quarter, left:left + quarter] = tile
    return out
