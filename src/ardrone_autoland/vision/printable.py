"""Printable markers and landing pads at their exact physical size (SVG, or PNG at a DPI).

A sheet is built once as black rectangles and caption lines in millimetres, then written
as SVG (``width``/``height`` in mm, so printers keep the scale) or rasterised to PNG with
the resolution stored in its ``pHYs`` chunk.
"""

from __future__ import annotations

import html
import struct
import zlib
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from ardrone_autoland.vision.dictionaries import DictionarySpec, aruco_dictionary, dictionary_label
from ardrone_autoland.vision.markers import LandingPad, marker_bits


@dataclass(frozen=True, slots=True)
class Sheet:
    """Black rectangles ``(x, y, w, h)`` in mm from the top-left corner, and captions."""

    width_mm: float
    height_mm: float
    rects_mm: tuple[tuple[float, float, float, float], ...]
    captions: tuple[tuple[float, float, float, str], ...]  # (x, baseline y, font mm, text)


def _canonical(dictionary: DictionarySpec) -> str:
    aruco_dictionary(dictionary)  # validates it
    return dictionary_label(dictionary)


def _marker_rects(
    dictionary: DictionarySpec, marker_id: int, size_mm: float, x0_mm: float, y0_mm: float
) -> list[tuple[float, float, float, float]]:
    bits = marker_bits(dictionary, marker_id)
    cells = bits.shape[0]
    cell = size_mm / cells
    rects = []
    for r in range(cells):
        c = 0
        while c < cells:
            if bits[r, c] == 0:  # black: merge the run so the SVG has no hairline seams
                start = c
                while c < cells and bits[r, c] == 0:
                    c += 1
                rects.append((x0_mm + start * cell, y0_mm + r * cell, (c - start) * cell, cell))
            else:
                c += 1
    return rects


def marker_sheet(
    marker_id: int,
    size_m: float,
    dictionary: DictionarySpec = "ARUCO_ORIGINAL",
    *,
    quiet_zone_m: float | None = None,
) -> Sheet:
    """One marker, ``size_m`` across its black border, with a white quiet zone and caption.

    The quiet zone defaults to two cells (at least 1 cm): the detector needs white around
    the black border to find the square, and a floor or a table edge is not white.
    """
    if size_m <= 0:
        raise ValueError("size_m must be positive")
    name = _canonical(dictionary)
    size_mm = size_m * 1000.0
    cells = marker_bits(dictionary, marker_id).shape[0]
    quiet_mm = max(2 * size_mm / cells, 10.0) if quiet_zone_m is None else quiet_zone_m * 1000.0
    font = max(3.0, min(8.0, size_mm * 0.04))
    caption_h = 2.2 * font
    rects = _marker_rects(dictionary, marker_id, size_mm, quiet_mm, quiet_mm)
    width = size_mm + 2 * quiet_mm
    height = size_mm + 2 * quiet_mm + caption_h
    text = f"{name} id {marker_id}  {size_mm / 10:.1f} cm (black square)  print at 100 %"
    return Sheet(
        width, height, tuple(rects), ((quiet_mm, size_mm + 2 * quiet_mm + font, font, text),)
    )


def pad_sheet(pad: LandingPad, dictionary: DictionarySpec = "ARUCO_ORIGINAL") -> Sheet:
    """Every marker of ``pad`` at its place (the pad frame's y axis points up the sheet)."""
    name = _canonical(dictionary)
    x_min, x_max, y_min, y_max = pad.extent_m()
    smallest = min(m.size_m for m in pad.markers)
    cells = marker_bits(dictionary, pad.main.marker_id).shape[0]
    quiet_mm = max(10.0, 2000.0 * smallest / cells)  # two cells of the smallest marker
    rects: list[tuple[float, float, float, float]] = []
    for m in pad.markers:
        size_mm = m.size_m * 1000.0
        x0 = quiet_mm + (m.center_xy_m[0] - m.size_m / 2 - x_min) * 1000.0
        y0 = quiet_mm + (y_max - (m.center_xy_m[1] + m.size_m / 2)) * 1000.0
        rects += _marker_rects(dictionary, m.marker_id, size_mm, x0, y0)
    width = (x_max - x_min) * 1000.0 + 2 * quiet_mm
    body_h = (y_max - y_min) * 1000.0 + 2 * quiet_mm
    font = max(3.0, min(6.0, width * 0.02))
    main = pad.main
    # One caption part per marker size (the ring, a nested marker), largest first.
    by_size: dict[float, list[int]] = {}
    for m in pad.markers[1:]:
        by_size.setdefault(round(m.size_m, 6), []).append(m.marker_id)
    parts = []
    for size_m, ids in sorted(by_size.items(), reverse=True):
        ids.sort()
        contiguous = len(ids) > 1 and ids == list(range(ids[0], ids[-1] + 1))
        id_text = f"ids {ids[0]}-{ids[-1]}" if contiguous else "id" + "s" * (len(ids) > 1)
        if not contiguous:
            id_text += " " + ", ".join(map(str, ids))
        parts.append(f"{len(ids)} x {size_m * 100:.1f} cm {id_text}")
    lines = [
        f"landing pad {name}: main id {main.marker_id} {main.size_m * 100:.1f} cm",
        "+ " + " + ".join(parts) + "; print at 100 %" if parts else "print at 100 %",
    ]
    captions = tuple(
        (quiet_mm, body_h + font * (1 + 1.4 * i), font, line) for i, line in enumerate(lines)
    )
    return Sheet(width, body_h + font * (1.4 * len(lines) + 0.8), tuple(rects), captions)


def sheet_svg(sheet: Sheet) -> str:
    """SVG text with its size in millimetres (one user unit = 1 mm)."""
    w, h = sheet.width_mm, sheet.height_mm
    parts = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{w:.4f}mm" height="{h:.4f}mm" '
        f'viewBox="0 0 {w:.4f} {h:.4f}" shape-rendering="crispEdges">',
        f'<rect x="0" y="0" width="{w:.4f}" height="{h:.4f}" fill="#ffffff"/>',
    ]
    parts += [
        f'<rect x="{x:.4f}" y="{y:.4f}" width="{rw:.4f}" height="{rh:.4f}" fill="#000000"/>'
        for x, y, rw, rh in sheet.rects_mm
    ]
    for x, y, f, t in sheet.captions:
        # A small marker's sheet is narrower than its caption: squeeze the text to the
        # sheet (an average sans-serif glyph is ~0.55 em wide) rather than let it be cut.
        room = w - 2 * x
        fit = (
            f' textLength="{room:.3f}" lengthAdjust="spacingAndGlyphs"'
            if 0.55 * f * len(t) > room > 0
            else ""
        )
        parts.append(
            f'<text x="{x:.3f}" y="{y:.3f}" font-family="sans-serif" font-size="{f:.3f}"'
            f'{fit} fill="#000000">{html.escape(t)}</text>'
        )
    parts.append("</svg>")
    return "\n".join(parts) + "\n"


def sheet_raster(sheet: Sheet, dpi: float = 300.0) -> NDArray[np.uint8]:
    """Grayscale raster of ``sheet`` at ``dpi``; each cell edge rounds to the nearest pixel."""
    px_per_mm = dpi / 25.4
    w = round(sheet.width_mm * px_per_mm)
    h = round(sheet.height_mm * px_per_mm)
    img = np.full((h, w), 255, dtype=np.uint8)
    for x, y, rw, rh in sheet.rects_mm:
        x0, y0 = round(x * px_per_mm), round(y * px_per_mm)
        x1, y1 = round((x + rw) * px_per_mm), round((y + rh) * px_per_mm)
        img[y0:y1, x0:x1] = 0
    for x, y, f, text in sheet.captions:
        # Hershey fonts are ~21 units tall at scale 1 for 30 px; scale to the font size,
        # and shrink to fit the sheet (Hershey glyphs are wider than an SVG sans-serif).
        scale = f * px_per_mm / 30.0
        thickness = max(1, round(scale * 1.5))
        room = w - 2 * round(x * px_per_mm)
        (tw, _), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, thickness)
        if tw > room > 0:
            scale *= room / tw
        cv2.putText(
            img,
            text,
            (round(x * px_per_mm), round(y * px_per_mm)),
            cv2.FONT_HERSHEY_SIMPLEX,
            scale,
            0,
            thickness,
            cv2.LINE_AA,
        )
    return img


def sheet_png(sheet: Sheet, dpi: float = 300.0) -> bytes:
    """PNG bytes with a ``pHYs`` chunk so that printing at 100 % gives the physical size."""
    ok, buf = cv2.imencode(".png", sheet_raster(sheet, dpi))
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return _with_phys(buf.tobytes(), dpi)


def _with_phys(png: bytes, dpi: float) -> bytes:
    ppm = round(dpi / 0.0254)
    body = b"pHYs" + struct.pack(">IIB", ppm, ppm, 1)
    chunk = struct.pack(">I", 9) + body + struct.pack(">I", zlib.crc32(body) & 0xFFFFFFFF)
    # The chunk must come before IDAT; right after IHDR (8-byte signature + 25-byte IHDR).
    end_ihdr = 8 + 25
    return png[:end_ihdr] + chunk + png[end_ihdr:]


def png_dpi(png: bytes) -> float | None:
    """The DPI stored in a PNG's ``pHYs`` chunk (for tests and for checking a file)."""
    pos = 8
    while pos + 8 <= len(png):
        (length,) = struct.unpack(">I", png[pos : pos + 4])
        kind = png[pos + 4 : pos + 8]
        if kind == b"pHYs":
            ppm_x, _ppm_y, unit = struct.unpack(">IIB", png[pos + 8 : pos + 17])
            return ppm_x * 0.0254 if unit == 1 else None
        if kind == b"IDAT":
            return None
        pos += 12 + length
    return None
