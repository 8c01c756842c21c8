#!/usr/bin/env python3
"""Print the floor markers and foot tags at true size, as PDF pages or PNG images.

Each tag is drawn with its white quiet zone at the size given in the layout / feet file
(``size_m`` is the black square's edge), labelled with its ID, size and role, with an arrow
along the tag's x axis (from corner 0 to corner 1 as pupil-apriltags reports them) and a
100 mm scale bar per page to check the printer's scaling (print at 100 %, "actual size").

The pages are rasters at ``--dpi`` whose pixels print at exactly 1/dpi inch, so a tag's printed
edge is true to a pixel (0.04 mm at 600 dpi).

Usage:
    python tools/make_tag_sheet.py                      # writes tags/tag_sheet.pdf
    python tools/make_tag_sheet.py --layout configs/markers/default.yaml --feet configs/feet.yaml --output tags.png --dpi 300
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nao_lab.commands.common import writable_file
from nao_lab.errors import ConfigError
from nao_lab.vision.feet import default_feet, load_feet
from nao_lab.vision.layout import default_layout, load_layout
from nao_lab.vision.tag36h11 import PRINTED_OVER_SIZE, tag_image

#: A4 portrait [mm] and the margin kept free [mm].
PAGE_MM = (210.0, 297.0)
MARGIN_MM = 6.0
GAP_MM = 4.0
LABEL_MM = 10.0
#: Where the sheet goes without ``--output``.
DEFAULT_OUTPUT = Path("tags") / "tag_sheet.pdf"


@dataclass(frozen=True)
class SheetTag:
    """One tag to print: ID, black-square edge [m], label."""

    tag_id: int
    size_m: float
    label: str


def tags_to_print(layout_path: str | None, feet_path: str | None) -> list[SheetTag]:
    """The layout's markers and the feet's tags."""
    layout = load_layout(layout_path) if layout_path else default_layout()
    feet = load_feet(feet_path) if feet_path else default_feet()
    tags = [SheetTag(m.tag_id, m.size_m, f"marker at ({m.center_m[0]:.2f}, {m.center_m[1]:.2f}) m") for m in layout.markers]
    tags += [SheetTag(m.tag_id, m.size_m, f"check marker at ({m.center_m[0]:.2f}, {m.center_m[1]:.2f}) m") for m in layout.check_markers]
    tags += [SheetTag(f.tag_id, f.size_m, f"{f.side} foot") for f in feet.feet]
    return tags


def layout_pages(tags: list[SheetTag]) -> list[list[tuple[SheetTag, float, float]]]:
    """Shelf-pack the tags on A4 pages: per page, (tag, x_mm, y_mm) of each tag's top-left corner."""
    pages: list[list[tuple[SheetTag, float, float]]] = [[]]
    x, y, shelf = MARGIN_MM, MARGIN_MM, 0.0
    usable_w = PAGE_MM[0] - 2 * MARGIN_MM
    usable_h = PAGE_MM[1] - 2 * MARGIN_MM - 10.0  # room for the scale bar
    for tag in sorted(tags, key=lambda t: -t.size_m):
        edge = tag.size_m * 1000.0 * PRINTED_OVER_SIZE
        if edge > usable_w or edge + LABEL_MM > usable_h:
            raise SystemExit(f"tag {tag.tag_id} ({edge:.0f} mm printed) does not fit on an A4 page")
        if x + edge > MARGIN_MM + usable_w:
            x, y, shelf = MARGIN_MM, y + shelf + GAP_MM, 0.0
        if y + edge + LABEL_MM > MARGIN_MM + usable_h:
            pages.append([])
            x, y, shelf = MARGIN_MM, MARGIN_MM, 0.0
        pages[-1].append((tag, x, y))
        x += edge + GAP_MM
        shelf = max(shelf, edge + LABEL_MM)
    return pages


def render_page(page: list[tuple[SheetTag, float, float]], dpi: float) -> np.ndarray:
    """One page as a grayscale image at ``dpi`` (tag cells are snapped to whole pixels)."""
    import cv2

    px_per_mm = dpi / 25.4
    canvas = np.full((int(round(PAGE_MM[1] * px_per_mm)), int(round(PAGE_MM[0] * px_per_mm))), 255, np.uint8)
    for tag, x_mm, y_mm in page:
        cell_px = tag.size_m * 1000.0 / 8 * px_per_mm
        image = tag_image(tag.tag_id, 1)
        edge_px = int(round(cell_px * 10))
        scaled = cv2.resize(image, (edge_px, edge_px), interpolation=cv2.INTER_NEAREST)
        top, left = int(round(y_mm * px_per_mm)), int(round(x_mm * px_per_mm))
        canvas[top : top + edge_px, left : left + edge_px] = scaled
        cv2.rectangle(canvas, (left, top), (left + edge_px - 1, top + edge_px - 1), 200, 1)  # cutting guide
        # x axis of the tag frame: along the bottom edge, left to right.
        y_arrow = top + edge_px + int(2.5 * px_per_mm)
        cv2.arrowedLine(canvas, (left + int(cell_px), y_arrow), (left + int(5 * cell_px), y_arrow), 0, max(1, int(0.4 * px_per_mm)), tipLength=0.25)
        text = f"id {tag.tag_id}, {tag.size_m * 1000:.0f} mm, {tag.label}; arrow: tag x axis"
        cv2.putText(
            canvas, text, (left, y_arrow + int(5.5 * px_per_mm)), cv2.FONT_HERSHEY_SIMPLEX, 0.09 * px_per_mm, 0, max(1, int(0.15 * px_per_mm)), cv2.LINE_AA
        )
    # 100 mm scale bar at the bottom.
    y = int((PAGE_MM[1] - MARGIN_MM) * px_per_mm)
    x0 = int(MARGIN_MM * px_per_mm)
    cv2.line(canvas, (x0, y), (x0 + int(round(100 * px_per_mm)), y), 0, max(1, int(0.5 * px_per_mm)))
    for tick in (0, 50, 100):
        x = x0 + int(round(tick * px_per_mm))
        cv2.line(canvas, (x, y - int(2 * px_per_mm)), (x, y + int(2 * px_per_mm)), 0, max(1, int(0.3 * px_per_mm)))
    cv2.putText(
        canvas,
        "100 mm: check this length after printing at 100 % scale",
        (x0 + int(105 * px_per_mm), y + int(1.2 * px_per_mm)),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.09 * px_per_mm,
        0,
        max(1, int(0.15 * px_per_mm)),
        cv2.LINE_AA,
    )
    return canvas


def write_pdf(pages: list[np.ndarray], path: Path, dpi: float) -> list[Path]:
    """Write page images to one A4 PDF, each pixel 1/dpi inch, the image's top-left corner at
    the page's.

    Each page is one 8-bit gray image, deflated, that the viewer shows without smoothing. (A
    matplotlib figure took a minute at 600 dpi: it resamples and colour-maps every page.)
    """
    import zlib

    page_pt = (PAGE_MM[0] / 25.4 * 72.0, PAGE_MM[1] / 25.4 * 72.0)
    objects: list[bytes] = [b"<< /Type /Catalog /Pages 2 0 R >>", b""]  # the page tree, filled in below
    kids = []
    for page in pages:
        height_px, width_px = page.shape
        width_pt, height_pt = width_px / dpi * 72.0, height_px / dpi * 72.0
        pixels = zlib.compress(np.ascontiguousarray(page, dtype=np.uint8).tobytes(), 6)
        image = _pdf_stream(
            f"/Type /XObject /Subtype /Image /Width {width_px} /Height {height_px} /ColorSpace /DeviceGray "
            "/BitsPerComponent 8 /Interpolate false /Filter /FlateDecode",
            pixels,
        )
        contents = _pdf_stream("", f"q {width_pt:.4f} 0 0 {height_pt:.4f} 0 {page_pt[1] - height_pt:.4f} cm /Im0 Do Q".encode())
        number = len(objects) + 1
        kids.append(f"{number} 0 R")
        objects.append(
            f"<< /Type /Page /Parent 2 0 R /MediaBox [0 0 {page_pt[0]:.4f} {page_pt[1]:.4f}] "
            f"/Resources << /XObject << /Im0 {number + 2} 0 R >> >> /Contents {number + 1} 0 R >>".encode()
        )
        objects += [contents, image]
    objects[1] = f"<< /Type /Pages /Kids [{' '.join(kids)}] /Count {len(kids)} >>".encode()
    out = bytearray(b"%PDF-1.4\n")
    offsets = []
    for number, body in enumerate(objects, start=1):
        offsets.append(len(out))
        out += f"{number} 0 obj\n".encode() + body + b"\nendobj\n"
    xref = len(out)
    out += f"xref\n0 {len(objects) + 1}\n0000000000 65535 f \n".encode()
    out += b"".join(f"{offset:010d} 00000 n \n".encode() for offset in offsets)
    out += f"trailer\n<< /Size {len(objects) + 1} /Root 1 0 R >>\nstartxref\n{xref}\n%%EOF\n".encode()
    path.write_bytes(bytes(out))
    return [path]


def _pdf_stream(entries: str, data: bytes) -> bytes:
    """A PDF stream object: its dictionary (``entries`` and the data's /Length) and its data."""
    return f"<< {entries} /Length {len(data)} >>\nstream\n".encode() + data + b"\nendstream"


def write_png(pages: list[np.ndarray], path: Path, dpi: float) -> list[Path]:
    """Write page images as 8-bit gray PNGs that carry their resolution (name_1.png, ... for
    more than one page)."""
    from PIL import Image  # matplotlib's own image library

    written = []
    for number, page in enumerate(pages, start=1):
        file = path if len(pages) == 1 else path.with_name(f"{path.stem}_{number}.png")
        Image.fromarray(page).save(file, dpi=(dpi, dpi))
        written.append(file)
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--layout", help="marker layout YAML (default: the shipped layout)")
    parser.add_argument("--feet", help="feet YAML (default: the shipped feet)")
    parser.add_argument("--output", default=str(DEFAULT_OUTPUT), help=f"output .pdf, or .png (one file per page: name_1.png, ...; default {DEFAULT_OUTPUT})")
    parser.add_argument("--dpi", type=float, default=600.0, help="resolution (default 600)")
    args = parser.parse_args(argv)
    try:
        output = writable_file(args.output, "--output")  # refused before the pages are rendered
    except ConfigError as error:
        raise SystemExit(f"make_tag_sheet: {error}") from None
    pages = [render_page(page, args.dpi) for page in layout_pages(tags_to_print(args.layout, args.feet))]
    if output.suffix.lower() == ".pdf":
        written = write_pdf(pages, output, args.dpi)
    elif output.suffix.lower() == ".png":
        written = write_png(pages, output, args.dpi)
    else:
        raise SystemExit("--output must end in .pdf or .png")
    print(f"wrote {len(pages)} page(s) at {args.dpi:g} dpi: {', '.join(str(p) for p in written)}")
    print("print at 100 % (actual size), then check the 100 mm scale bar on each page with a ruler")
    return 0


if __name__ == "__main__":
    sys.exit(main())
