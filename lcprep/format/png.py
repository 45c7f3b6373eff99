"""lcprep's PNG encoders: :func:`encode_image` for colour pictures (preview sheets, the MCAP
export's flow images), and a greyscale writer that assembles an image from independently
compressed row blocks (flow.png members).

A flow member is a vertical strip of ``N - 1`` fields, and a field is shared by every window that
overlaps it (up to ``horizon`` windows, and every TTE of an NLC clip). Compressing the strip of
each window again is most of what packing costs, so each block (one field's rows) is filtered and
deflated once, and a window's PNG is the concatenation of its blocks' pieces:

* filtering: the first row of a block is stored unfiltered (type 0) and the others use the UP
  filter (type 2), so a block never refers to a row outside itself. Flow fields are smooth down
  their columns; UP is what libpng's adaptive choice picks for nearly every such row anyway;
* compression: raw deflate with zlib's RLE strategy (matches at distance 1 only, so a fresh
  compressor per block loses nothing), ended by a sync flush: byte-aligned, not final, so pieces
  concatenate into one valid deflate stream. An empty final block and the Adler-32 of the whole
  (combined from the blocks' own, no second pass over the pixels) close the zlib stream;
* layout: signature, IHDR (8-bit greyscale), one IDAT, IEND.

Any PNG decoder reads the result. Same pixels and same zlib give the same bytes (the zlib
version is recorded in every manifest).
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

SIGNATURE = b"\x89PNG\r\n\x1a\n"
_MOD_ADLER = 65521
_ZLIB_HEADER = b"\x78\x01"  # deflate, 32 KiB window, "fastest" level hint; (0x7801 % 31 == 0)
_FINAL_EMPTY_BLOCK = b"\x03\x00"  # BFINAL=1, fixed Huffman, end-of-block only
_FILTER_NONE, _FILTER_UP = 0, 2
_LEVEL, _MEM_LEVEL = 1, 9  # with Z_RLE the level changes nothing; memLevel 9: larger, fewer blocks


@dataclass(frozen=True)
class Block:
    """``rows`` rows of ``width`` pixels, filtered and deflated on their own."""

    width: int
    rows: int
    deflated: bytes  # raw deflate, sync-flushed: concatenable
    adler: int  # Adler-32 of the filtered bytes (filter byte + row, per row)

    @property
    def raw_length(self) -> int:
        return self.rows * (self.width + 1)


def block(rows: np.ndarray) -> Block:
    """Filter and deflate a (rows, width) uint8 image block."""
    if rows.dtype != np.uint8 or rows.ndim != 2 or rows.shape[0] < 1 or rows.shape[1] < 1:
        raise ValueError(f"a PNG block is a non-empty 2-D uint8 array, got {rows.dtype} {rows.shape}")
    h, w = rows.shape
    filtered = np.empty((h, w + 1), np.uint8)
    filtered[0, 0] = _FILTER_NONE
    filtered[1:, 0] = _FILTER_UP
    filtered[0, 1:] = rows[0]
    np.subtract(rows[1:], rows[:-1], out=filtered[1:, 1:])  # uint8 wraps: PNG's modulo-256 difference
    raw = filtered.data
    c = zlib.compressobj(_LEVEL, zlib.DEFLATED, -15, _MEM_LEVEL, zlib.Z_RLE)
    deflated = c.compress(raw) + c.flush(zlib.Z_SYNC_FLUSH)
    return Block(w, h, deflated, zlib.adler32(raw))


def adler32_combine(adler1: int, adler2: int, length2: int) -> int:
    """Adler-32 of ``a + b`` from that of ``a``, that of ``b`` and ``len(b)``.

    With A = 1 + sum of bytes and B = sum of the running A values, appending ``b`` adds its own A
    (less its initial 1) to A, and to B its own B plus ``len(b)`` times A of ``a`` less one.
    """
    a1, b1 = adler1 & 0xFFFF, adler1 >> 16
    a2, b2 = adler2 & 0xFFFF, adler2 >> 16
    a = (a1 + a2 - 1) % _MOD_ADLER
    b = (b1 + b2 + length2 * (a1 - 1)) % _MOD_ADLER
    return (b << 16) | a


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(data, zlib.crc32(kind)))


def assemble(blocks: Sequence[Block]) -> bytes:
    """The PNG whose rows are the blocks' rows, top to bottom (all blocks of one width)."""
    if not blocks:
        raise ValueError("a PNG needs at least one block")
    width = blocks[0].width
    if any(b.width != width for b in blocks):
        raise ValueError(f"PNG blocks of different widths: {sorted({b.width for b in blocks})}")
    height = sum(b.rows for b in blocks)
    adler = 1
    for b in blocks:
        adler = adler32_combine(adler, b.adler, b.raw_length)
    idat = b"".join([_ZLIB_HEADER, *(b.deflated for b in blocks), _FINAL_EMPTY_BLOCK, struct.pack(">I", adler)])
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return SIGNATURE + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", idat) + _chunk(b"IEND", b"")


def encode_grey(image: np.ndarray, block_rows: int) -> bytes:
    """A (H, W) uint8 image as PNG, in blocks of ``block_rows`` rows (the last may be shorter)."""
    if image.ndim != 2:
        raise ValueError(f"expected a 2-D greyscale image, got shape {image.shape}")
    step = max(1, int(block_rows))
    return assemble([block(image[i : i + step]) for i in range(0, image.shape[0], step)])


def encode_image(rgb: np.ndarray, compression: int) -> bytes:
    """An (H, W, 3) uint8 RGB image as PNG bytes, by OpenCV at zlib level ``compression`` (0-9)."""
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(rgb[..., ::-1]),
                           [cv2.IMWRITE_PNG_COMPRESSION, int(compression)])
    if not ok:
        raise ValueError(f"cannot PNG-encode an image of shape {rgb.shape}")
    return buf.tobytes()
