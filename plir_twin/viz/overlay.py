"""What is drawn over a rendered frame: the closest-approach marker, the waypoints' dots, the text (issue 30).

The marker and the dots are drawn in the image (after MuJoCo has drawn the scene), in two tones: a light core on a dark
casing. Whatever lies behind them (the red clamp, the dark sky of the side view, the light floor of the top view),
one of the two tones stands out from it: with relative luminances 1 (white) and 0 (black), a background of luminance
L has a contrast ratio of at least sqrt(1.05 / 0.05) = 4.58:1 with one of them (WCAG 2.x's ratio,
:func:`contrast_ratio`; 3:1 is its threshold for graphics), and the core against its casing 21:1; the dots' pale cyan
(0.84) on black, at least 4.22:1. Drawn in the image,
they are never hidden behind the robot or the clamp, and their widths are pixels (scaled with the image's width),
so a 5 mm gap in a 360 px tile still shows. tests/test_render.py measures the rendered pixels.
"""

from __future__ import annotations

#: The closest-approach marker: a line between the two closest points with a dot at each end, its core over its casing (RGB, 0-255).
MARKER_CORE_RGB = (255, 255, 255)
MARKER_CASING_RGB = (0, 0, 0)
#: The waypoints' dots: a pale cyan fill (relative luminance 0.84) inside a dark ring (RGB, 0-255).
WAYPOINT_FILL_RGB = (140, 255, 255)
WAYPOINT_RING_RGB = (0, 0, 0)
#: Widths in pixels of a 360 px wide image (scaled with the width, never below these at 360 px): the marker's core and
#: its casing (the core's width plus a dark edge each side), the core's radius at its ends (the casing's: 2 px more), the
#: waypoints' dots' radius and ring.
MARKER_CORE_PX, MARKER_CASING_PX, MARKER_END_PX = 2, 6, 2
WAYPOINT_RADIUS_PX, WAYPOINT_RING_PX = 5, 2
#: The distance's label: dark text on a light band edged in the casing's tone.
LABEL_TEXT_RGB, LABEL_BAND_RGBA = (0, 0, 0), (255, 255, 255, 230)


def relative_luminance(rgb) -> float:
    """WCAG 2.x relative luminance of an sRGB colour ``rgb`` (three values 0-255): 0 (black) to 1 (white)."""
    def linear(c: float) -> float:
        c = c / 255.0
        return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4

    r, g, b = (linear(float(c)) for c in rgb[:3])
    return 0.2126 * r + 0.7152 * g + 0.0722 * b


def contrast_ratio(a, b) -> float:
    """WCAG 2.x contrast ratio of two sRGB colours (0-255): (L_light + 0.05) / (L_dark + 0.05), 1 to 21."""
    la, lb = sorted((relative_luminance(a), relative_luminance(b)), reverse=True)
    return (la + 0.05) / (lb + 0.05)


def font(size: int):
    """Pillow's default font at ``size`` px (its bitmap font on Pillow < 10.1)."""
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1
        return ImageFont.load_default()


def wrap(text: str, fnt, width: int) -> list[str]:
    """``text`` broken at spaces into lines no wider than ``width`` pixels in ``fnt`` (a longer word stays whole)."""
    lines: list[str] = []
    for word in text.split():
        if lines and fnt.getlength(f"{lines[-1]} {word}") <= width:
            lines[-1] += f" {word}"
        else:
            lines.append(word)
    return lines


def _scale(px: int, width: int) -> int:
    return max(px, round(px * width / 360))


def _marker(draw, a, b, width: int) -> None:
    """The line from pixel ``a`` to pixel ``b`` with a dot at each end: the casing first, then the core over it."""
    for colour, w, r in ((MARKER_CASING_RGB, _scale(MARKER_CASING_PX, width), _scale(MARKER_END_PX, width) + 2),
                         (MARKER_CORE_RGB, _scale(MARKER_CORE_PX, width), _scale(MARKER_END_PX, width))):
        draw.line([tuple(a), tuple(b)], fill=colour, width=w)
        for x, y in (a, b):
            draw.ellipse((x - r, y - r, x + r, y + r), fill=colour)


def _label(draw, xy, text: str, width: int, height: int, dots=(), clear: float = 0.0, size: int = 14) -> None:
    """``text`` on a light band beside pixel ``xy``: above and right of it, else above-left, below-right, below-left,
    the first place that covers none of the ``dots`` (within ``clear`` px of one), or the one that covers fewest;
    kept inside the image."""
    fnt = font(size)
    x0, y0, x1, y1 = draw.textbbox((0, 0), text, font=fnt)
    tw, th = x1 - x0, y1 - y0

    def place(dx: int, dy: int):
        x = min(max(xy[0] + (10 if dx > 0 else -10 - tw), 2), width - tw - 4)
        y = min(max(xy[1] + (-th - 12 if dy < 0 else 12), 2), height - th - 4)
        box = (x - 3, y + y0 - 2, x + x1 + 3, y + y1 + 2)
        covered = sum(box[0] - clear <= px <= box[2] + clear and box[1] - clear <= py <= box[3] + clear for px, py in dots)
        return covered, x, y, box

    spots = [place(dx, dy) for dy in (-1, 1) for dx in (1, -1)]
    _, x, y, box = min(spots, key=lambda s: s[0])  # the first of the fewest covered
    draw.rectangle(box, fill=LABEL_BAND_RGBA, outline=MARKER_CASING_RGB, width=1)
    draw.text((x, y), text, fill=LABEL_TEXT_RGB, font=fnt)


def _caption(draw, lines: list[str], width: int, size: int = 15) -> None:
    """Text lines in the top-left corner on a translucent band (time stamp, title, honesty note), each wrapped to the
    image's width (a caption is never cut off at the edge)."""
    fnt = font(size)
    y = 4
    for line in (part for text in lines if text for part in wrap(text, fnt, width - 14)):
        box = draw.textbbox((6, y), line, font=fnt)
        draw.rectangle((box[0] - 3, box[1] - 2, box[2] + 3, box[3] + 2), fill=(0, 0, 0, 110))
        draw.text((6, y), line, fill=(255, 255, 255, 255), font=fnt)
        y = box[3] + 5


def draw_overlay(image, dots=(), marker=None, lines=()):
    """``image`` (H, W, 3) uint8 with, drawn over it, the waypoints' ``dots`` (pixels (x, y)), the closest-approach
    ``marker`` (pixel_a, pixel_b, text) or None, and the caption ``lines`` top left; a new array."""
    import numpy as np
    from PIL import Image, ImageDraw

    img = Image.fromarray(np.ascontiguousarray(image))
    draw = ImageDraw.Draw(img, "RGBA")
    w, h = img.size
    r, ring = _scale(WAYPOINT_RADIUS_PX, w), _scale(WAYPOINT_RING_PX, w)
    for x, y in dots:
        draw.ellipse((x - r, y - r, x + r, y + r), fill=WAYPOINT_FILL_RGB, outline=WAYPOINT_RING_RGB, width=ring)
    if marker is not None:
        a, b, text = marker
        _marker(draw, a, b, w)
        _label(draw, ((a[0] + b[0]) / 2, (a[1] + b[1]) / 2), text, w, h, dots, r + ring)
    _caption(draw, list(lines), w)
    return np.asarray(img)
