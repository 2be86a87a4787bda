"""Procedural texture images for catalog objects (stripes, labels with printed text, noise, logos).

Texture layout (shared with :mod:`r1det.sim.meshes`): rows ``0 .. H*7/8`` hold the decorated surface
(image row 0 is the top of a label, column 0 its left end); the bottom eighth is a solid "edge" band
used for caps and box sides, sampled at texture coordinate :data:`EDGE_UV`.
"""
from __future__ import annotations

import cv2
import numpy as np

from .catalog import ObjectInstance

#: (u, v) texture coordinate inside the solid edge band.
EDGE_UV: tuple[float, float] = (0.5, 15.0 / 16.0)
#: Fraction of the texture height taken by the decorated area.
MAIN_FRACTION = 7.0 / 8.0

_FONT = cv2.FONT_HERSHEY_SIMPLEX


def _bgr255(rgb: tuple[float, float, float]) -> tuple[int, int, int]:
    """RGB in 0..1 -> a colour tuple in 0..255 for cv2 drawing (we draw in RGB order throughout)."""
    return (int(rgb[0] * 255), int(rgb[1] * 255), int(rgb[2] * 255))


def _contrast(rgb: tuple[float, float, float]) -> tuple[int, int, int]:
    """Black or white, whichever reads better on ``rgb``."""
    lum = 0.299 * rgb[0] + 0.587 * rgb[1] + 0.114 * rgb[2]
    return (20, 20, 20) if lum > 0.55 else (245, 245, 245)


def put_text_fit(img: np.ndarray, text: str, center: tuple[int, int], max_w: int, max_h: int,
                 color: tuple[int, int, int], thickness_ratio: float = 0.12) -> None:
    """Draw ``text`` centred at ``center`` (x, y pixels), scaled to fit ``max_w`` x ``max_h`` pixels."""
    (w, h), _ = cv2.getTextSize(text, _FONT, 1.0, 2)
    scale = min(max_w / max(w, 1), max_h / max(h, 1))
    thick = max(1, int(round(scale * h * thickness_ratio)))
    (w, h), _ = cv2.getTextSize(text, _FONT, scale, thick)
    org = (int(center[0] - w / 2), int(center[1] + h / 2))
    cv2.putText(img, text, org, _FONT, scale, color, thick, cv2.LINE_AA)


def _logo(img: np.ndarray, rng: np.random.Generator, center: tuple[int, int], r: int,
          color: tuple[int, int, int]) -> None:
    """A simple logo: disc, ring, triangle, star or diamond of radius ``r`` pixels."""
    kind = int(rng.integers(0, 5))
    cx, cy = center
    if kind == 0:
        cv2.circle(img, center, r, color, -1, cv2.LINE_AA)
    elif kind == 1:
        cv2.circle(img, center, r, color, max(2, r // 4), cv2.LINE_AA)
    else:
        n = {2: 3, 3: 10, 4: 4}[kind]
        ang = np.arange(n) * 2 * np.pi / n - np.pi / 2
        rad = np.where(np.arange(n) % 2 == 1, r * 0.45, r) if kind == 3 else np.full(n, r)
        pts = np.stack([cx + rad * np.cos(ang), cy + rad * np.sin(ang)], 1).astype(np.int32)
        cv2.fillPoly(img, [pts], color, cv2.LINE_AA)


def _noise(rng: np.random.Generator, h: int, w: int, cells: int) -> np.ndarray:
    """Smooth noise in 0..1, float32 [h, w]: a random grid of ``cells`` rows upsampled bicubically."""
    grid = rng.uniform(0, 1, (cells, max(2, cells * w // h))).astype(np.float32)
    return np.clip(cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC), 0, 1)


def make_texture(inst: ObjectInstance, width: int = 256, height: int = 128) -> np.ndarray:
    """Render the procedural texture of ``inst``.

    Returns:
        uint8 [height, width, 3] RGB image; identical for identical instances.
    """
    if width < 32 or height < 16:
        raise ValueError(f"texture must be at least 32x16 pixels, got {width}x{height}")
    rng = np.random.default_rng(inst.texture_seed)
    main, second, accent = (_bgr255(c) for c in inst.colors)
    hm = int(height * MAIN_FRACTION)
    img = np.empty((height, width, 3), np.uint8)
    img[:] = main
    area = img[:hm]
    p = inst.pattern
    text_color = _contrast(inst.colors[0])
    if p == "stripes":
        n = int(rng.integers(3, 9))
        period = max(4, (hm if rng.uniform() < 0.5 else width) // n)
        yy, xx = np.mgrid[0:hm, 0:width]
        coord = [yy, xx, xx + yy][int(rng.integers(0, 3))]
        area[(coord // (period // 2)) % 2 == 1] = second
        put_text_fit(area, inst.text, (width // 2, hm // 2), width // 3, hm // 4, _contrast(inst.colors[1]))
    elif p == "band":
        y0, y1 = int(hm * rng.uniform(0.2, 0.35)), int(hm * rng.uniform(0.65, 0.8))
        area[y0:y1] = second
        cv2.line(area, (0, y0), (width, y0), accent, 2)
        cv2.line(area, (0, y1), (width, y1), accent, 2)
        put_text_fit(area, inst.text, (width // 2, (y0 + y1) // 2), int(width * 0.36), int((y1 - y0) * 0.6),
                     _contrast(inst.colors[1]))
        _logo(area, rng, (int(width * 0.8), (y0 + y1) // 2), (y1 - y0) // 3, accent)
    elif p == "dots":
        r = int(rng.integers(4, 10))
        step = r * 3
        for y in range(r, hm, step):
            for x in range((y // step) % 2 * step // 2 + r, width, step):
                cv2.circle(area, (x, y), r, second, -1, cv2.LINE_AA)
    elif p == "logo":
        _logo(area, rng, (width // 2, int(hm * 0.4)), int(hm * 0.28), second)
        put_text_fit(area, inst.text, (width // 2, int(hm * 0.82)), width // 3, hm // 6, text_color)
    elif p == "noise":
        t = _noise(rng, hm, width, int(rng.integers(3, 8)))[..., None]
        area[:] = (np.array(main) * (1 - t) + np.array(second) * t).astype(np.uint8)
        put_text_fit(area, inst.text, (width // 2, hm // 2), width // 3, hm // 5, _contrast(inst.colors[2]))
    elif p == "checker":
        c = int(rng.integers(8, 24))
        yy, xx = np.mgrid[0:hm, 0:width]
        area[((yy // c) + (xx // c)) % 2 == 1] = second
    elif p == "plain":
        y = int(hm * rng.uniform(0.2, 0.8))
        cv2.line(area, (0, y), (width, y), accent, int(rng.integers(2, 8)))
    elif p == "title":
        area[: hm // 6] = second
        area[hm - hm // 8:] = second
        put_text_fit(area, inst.text, (width // 2, int(hm * 0.4)), int(width * 0.8), hm // 5, text_color)
        _logo(area, rng, (width // 2, int(hm * 0.68)), hm // 9, accent)
    elif p == "badge":
        area[:] = (235, 235, 230)
        area[: hm // 4] = second
        put_text_fit(area, inst.text, (width // 2, hm // 8), int(width * 0.7), hm // 7, _contrast(inst.colors[1]))
        x0, y0, x1, y1 = width // 10, int(hm * 0.35), int(width * 0.42), int(hm * 0.92)
        cv2.rectangle(area, (x0, y0), (x1, y1), (180, 190, 200), -1)
        cv2.circle(area, ((x0 + x1) // 2, int(y0 + (y1 - y0) * 0.38)), (x1 - x0) // 5, main, -1, cv2.LINE_AA)
        cv2.ellipse(area, ((x0 + x1) // 2, y1), ((x1 - x0) // 3, (y1 - y0) // 3), 0, 180, 360, main, -1)
        for k in range(3):
            y = int(hm * (0.45 + 0.15 * k))
            cv2.line(area, (int(width * 0.5), y), (int(width * rng.uniform(0.7, 0.92)), y), (60, 60, 60), 3)
    elif p == "screen":
        area[:] = (15, 15, 18)
        m = width // 14
        yy = np.linspace(0, 1, hm - 2 * m)[:, None, None]
        area[m:hm - m, m:width - m] = (np.array(main) * (1 - yy) + np.array(second) * yy).astype(np.uint8)
        cols, rows = 4, 6
        cw, rh = (width - 2 * m) / cols, (hm - 2 * m) / rows
        for r in range(1, rows):
            for c in range(cols):
                col = tuple(int(v) for v in rng.integers(40, 255, 3))
                cx, cy = int(m + (c + 0.5) * cw), int(m + (r + 0.5) * rh)
                s = int(min(cw, rh) * 0.3)
                cv2.rectangle(area, (cx - s, cy - s), (cx + s, cy + s), col, -1)
        put_text_fit(area, inst.text.split()[0], (width // 2, int(m + 0.5 * rh)), width // 2, int(rh * 0.5),
                     (250, 250, 250))
    else:
        raise ValueError(f"unknown texture pattern {p!r} for {inst.name}")
    if p in ("dots", "checker", "plain"):
        # a small printed tag, so these patterns carry their word too
        x0, y0, x1, y1 = int(width * 0.36), int(hm * 0.62), int(width * 0.64), int(hm * 0.86)
        cv2.rectangle(area, (x0, y0), (x1, y1), _bgr255(inst.colors[2]), -1)
        put_text_fit(area, inst.text, ((x0 + x1) // 2, (y0 + y1) // 2), int((x1 - x0) * 0.85),
                     int((y1 - y0) * 0.6), _contrast(inst.colors[2]))
    img[hm:] = accent if p in ("plain", "checker", "dots") else second
    if p in ("badge", "title", "screen"):
        img[hm:] = main
    return img
