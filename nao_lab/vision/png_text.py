"""Text chunks of PNG files: a few words a PNG carries about itself.

A PNG is its 8-byte signature and a sequence of chunks (length, type, data, CRC); ``tEXt``
chunks hold a keyword and a Latin-1 text. They are written beside the pixels, so an image
says what it is without a file next to it, and read without decoding the pixels: only the
chunks before the image data are looked at.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

#: The first eight bytes of every PNG file.
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def with_text(png: bytes, keyword: str, text: str) -> bytes:
    """``png`` with a ``tEXt`` chunk ``keyword``: ``text`` right after its header.

    Characters outside Latin-1 (the chunk's encoding) become "?".

    Raises:
        ValueError: ``png`` is not a PNG, or the keyword is not 1-79 printable characters.
    """
    if not png.startswith(PNG_SIGNATURE) or png[12:16] != b"IHDR":
        raise ValueError("not a PNG image")
    if not 1 <= len(keyword) <= 79 or not keyword.isprintable():
        raise ValueError(f"a PNG text keyword has 1-79 printable characters, got {keyword!r}")
    header_end = len(PNG_SIGNATURE) + 12 + struct.unpack(">I", png[8:12])[0]
    text_chunk = _chunk(b"tEXt", keyword.encode("latin-1", "replace") + b"\0" + text.encode("latin-1", "replace"))
    return png[:header_end] + text_chunk + png[header_end:]


def read_text(path: str | Path) -> dict[str, str]:
    """The ``tEXt`` chunks before the image data of the PNG at ``path``, by keyword; {} for a
    file that is not a PNG (or is cut short)."""
    texts: dict[str, str] = {}
    with open(path, "rb") as file:
        if file.read(len(PNG_SIGNATURE)) != PNG_SIGNATURE:
            return texts
        while True:
            head = file.read(8)
            if len(head) < 8:
                return texts
            length, kind = struct.unpack(">I", head[:4])[0], head[4:]
            if kind in (b"IDAT", b"IEND"):
                return texts
            data = file.read(length)
            file.seek(4, 1)  # the CRC
            if kind == b"tEXt" and b"\0" in data:
                keyword, _, text = data.partition(b"\0")
                texts[keyword.decode("latin-1")] = text.decode("latin-1")
