"""Text and marks drawn on a frame with Pillow: lines of text at the top left, a banner for events at
the bottom centre, and rings round points of the picture (the ball as a policy perceives it)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from functools import cache

import numpy as np
from PIL import Image, ImageDraw, ImageFont


@dataclasses.dataclass(frozen=True)
class Marker:
    xy: tuple[float, float]
    """Pixel position (x right, y down)."""
    color: tuple[int, int, int]
    label: str = ""


@cache
def font(size: int) -> ImageFont.FreeTypeFont:
    return ImageFont.load_default(size=size)


def draw(image: np.ndarray, lines: Sequence[str] = (), banner: str = "", markers: Sequence[Marker] = ()) -> np.ndarray:
    """A copy of `image` (height, width, 3) with the text and marks on it."""
    picture = Image.fromarray(image).convert("RGBA")
    layer = Image.new("RGBA", picture.size, (0, 0, 0, 0))
    pen = ImageDraw.Draw(layer)
    height = picture.size[1]
    small, large = font(max(9, height // 28)), font(max(12, height // 12))
    radius = max(4, height // 40)
    for m in markers:
        x, y = m.xy
        if np.isfinite(x) and np.isfinite(y):
            pen.ellipse((x - radius, y - radius, x + radius, y + radius), outline=(*m.color, 255), width=2)
            if m.label:
                pen.text((x + radius + 2, y - radius), m.label, fill=(*m.color, 255), font=small)
    if lines:
        text = "\n".join(lines)
        box = pen.multiline_textbbox((6, 6), text, font=small, spacing=2)
        pen.rectangle((box[0] - 4, box[1] - 4, box[2] + 4, box[3] + 4), fill=(0, 0, 0, 140))
        pen.multiline_text((6, 6), text, fill=(255, 255, 255, 255), font=small, spacing=2)
    if banner:
        left = (picture.size[0] - pen.textlength(banner, font=large)) / 2
        box = pen.textbbox((left, 0), banner, font=large)
        top = height - 8 - box[3]
        pen.rectangle((box[0] - 8, top + box[1] - 4, box[2] + 8, top + box[3] + 4), fill=(0, 0, 0, 140))
        pen.text((left, top), banner, fill=(255, 220, 60, 255), font=large)
    return np.asarray(Image.alpha_composite(picture, layer).convert("RGB"))
