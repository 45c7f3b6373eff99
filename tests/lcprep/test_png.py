"""The block-assembled PNG writer (lcprep.format.png) and the flow member built on it (lcprep.format.sample)."""

from __future__ import annotations

import io
import struct
import zlib

import cv2
import numpy as np
import pytest
from PIL import Image

from lcprep.format import png
from lcprep.format.sample import decode_flow_codes, encode_flow_codes, encode_sample, flow_block


def chunks(data: bytes) -> list[tuple[bytes, bytes]]:
    """(type, data) of every chunk, each CRC checked."""
    assert data[:8] == png.SIGNATURE
    out, i = [], 8
    while i < len(data):
        (n,) = struct.unpack(">I", data[i : i + 4])
        kind, body = data[i + 4 : i + 8], data[i + 8 : i + 8 + n]
        (crc,) = struct.unpack(">I", data[i + 8 + n : i + 12 + n])
        assert crc == zlib.crc32(kind + body), kind
        out.append((kind, body))
        i += 12 + n
    return out


def images(seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    smooth = cv2.resize(rng.integers(0, 256, (5, 7), dtype=np.uint8), (64, 90), interpolation=cv2.INTER_LINEAR)
    return [
        rng.integers(0, 256, (37, 23), dtype=np.uint8),  # noise: nothing to compress
        smooth,
        np.full((12, 5), 255, np.uint8),
        np.zeros((1, 1), np.uint8),
    ]


@pytest.mark.parametrize("block_rows", [1, 3, 16, 1000])
def test_any_decoder_reads_back_the_exact_pixels(block_rows):
    for img in images(block_rows):
        data = png.encode_grey(img, block_rows)
        np.testing.assert_array_equal(cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED), img)
        with Image.open(io.BytesIO(data)) as im:
            assert im.mode == "L" and im.size == (img.shape[1], img.shape[0])
            np.testing.assert_array_equal(np.asarray(im), img)
        kinds = [k for k, _ in chunks(data)]
        assert kinds == [b"IHDR", b"IDAT", b"IEND"]


def test_the_idat_is_one_zlib_stream_of_the_filtered_rows():
    img = images(0)[1]
    data = png.encode_grey(img, 10)
    raw = zlib.decompress(dict(chunks(data))[b"IDAT"])  # checks the combined Adler-32 too
    rows = np.frombuffer(raw, np.uint8).reshape(img.shape[0], img.shape[1] + 1)
    # First row of each block unfiltered, the others UP: no block refers outside itself.
    assert rows[::10, 0].tolist() == [0] * len(rows[::10]) and set(np.delete(rows[:, 0], np.s_[::10])) == {2}
    np.testing.assert_array_equal(rows[::10, 1:], img[::10])


def test_adler32_combine_equals_adler32_of_the_concatenation():
    rng = np.random.default_rng(1)
    for _ in range(50):
        a = rng.integers(0, 256, int(rng.integers(0, 3000)), dtype=np.uint8).tobytes()
        b = rng.integers(0, 256, int(rng.integers(0, 70000)), dtype=np.uint8).tobytes()
        assert png.adler32_combine(zlib.adler32(a), zlib.adler32(b), len(b)) == zlib.adler32(a + b)
    big = b"\xff" * 200_000  # running sums past the modulus
    assert png.adler32_combine(zlib.adler32(big), zlib.adler32(big), len(big)) == zlib.adler32(big + big)


def test_blocks_made_apart_assemble_into_the_same_bytes():
    img = images(2)[1]
    whole = png.encode_grey(img, 30)
    parts = [png.block(np.ascontiguousarray(img[i : i + 30])) for i in range(0, img.shape[0], 30)]
    assert png.assemble(parts) == whole
    assert png.encode_grey(img, 30) == whole  # deterministic


def test_bad_blocks_are_refused():
    with pytest.raises(ValueError, match="at least one block"):
        png.assemble([])
    with pytest.raises(ValueError, match="different widths"):
        png.assemble([png.block(np.zeros((2, 3), np.uint8)), png.block(np.zeros((2, 4), np.uint8))])
    with pytest.raises(ValueError, match="uint8"):
        png.block(np.zeros((2, 3), np.uint16))
    with pytest.raises(ValueError, match="non-empty"):
        png.block(np.zeros((0, 3), np.uint8))


def flow_codes(seed: int, n: int = 5, s: int = 16) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q = rng.integers(118, 139, (n, s, s, 2), dtype=np.uint8)
    q[0, 0, 0] = (1, 255)  # saturated codes survive too
    return q


def test_flow_png_round_trips_and_prebuilt_blocks_give_the_same_member():
    q = flow_codes(3)
    name, data = encode_flow_codes(q, "png")
    assert name == "flow.png"
    np.testing.assert_array_equal(decode_flow_codes("png", data, len(q)), q)
    strip = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(strip[:16, :16], q[0, ..., 0])  # field 0, x on the left
    np.testing.assert_array_equal(strip[16:32, 16:], q[1, ..., 1])  # field 1, y on the right
    blocks = [flow_block(f) for f in q]
    assert encode_flow_codes(q, "png", blocks)[1] == data
    with pytest.raises(ValueError, match="4 flow blocks for 5"):
        encode_flow_codes(q, "png", blocks[:4])
    rgb = np.zeros((6, 16, 16, 3), np.uint8)
    meta = {"n_frames": 6}
    plain = encode_sample("k", rgb, q, 1, meta, "png", "png")
    assert encode_sample("k", rgb, q, 1, meta, "png", "png", flow_blocks=blocks) == plain
    # blocks are ignored for npy flow, which stores the codes themselves
    assert encode_sample("k", rgb, q, 1, meta, "png", "npy", flow_blocks=blocks)["flow.npy"] == \
        encode_flow_codes(q, "npy")[1]


def test_colour_images_decode_to_their_rgb_pixels_at_every_level():
    rgb = np.random.default_rng(5).integers(0, 256, (9, 13, 3), dtype=np.uint8)
    for level in (1, 6):  # the MCAP export's flow images, the preview sheets
        data = png.encode_image(rgb, level)
        assert np.array_equal(np.asarray(Image.open(io.BytesIO(data)).convert("RGB")), rgb)  # RGB, not BGR
