"""The sample encoding: the only module that knows how members are laid out in a shard.

A sample on disk is a WebDataset group of members sharing one key::

    KEY.rgb.jpg | KEY.rgb.png | KEY.rgb.npy     N RGB frames of S x S (images: a vertical filmstrip)
    KEY.flow.npy | KEY.flow.png                 N-1 flow fields, x and y, uint8-quantised
    KEY.cls                                     class as ASCII digits (0 NLC, 1 LLC, 2 RLC)
    KEY.json                                    metadata (schemas/sample.schema.json)

Every member has an extension stock decoders read; none is pickle. ``decode_sample`` is what the
trainer, the MCAP export and the previews call; nothing else parses members.
"""

from __future__ import annotations

import io
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from lcprep.config import FLOW_CODECS, RGB_CODECS
from lcprep.errors import IntegrityError
from lcprep.format import png

LOSSY_CODECS = frozenset({"jpg"})

# Flow quantisation: q = round(v / bound * 127) + 128, clipped to 1..255. Zero maps to 128 exactly
# and negation is exact (q -> 256 - q), so a horizontal flip can be done on the stored values.
FLOW_ZERO = 128
FLOW_STEPS = 127


@dataclass
class Sample:
    key: str
    rgb: np.ndarray  # (N, S, S, 3) uint8, RGB order
    flow: np.ndarray  # (N-1, S, S, 2) float32, pixels (x, y)
    label: int
    meta: dict[str, Any]


def quantise_flow(flow: np.ndarray, bound: float) -> np.ndarray:
    """float flow in pixels -> uint8 codes; values beyond +-bound saturate."""
    # In place on one float32 temporary: the same values as rint(v * k) + 128 clipped, fewer passes.
    q = np.multiply(flow, np.float32(FLOW_STEPS / bound), dtype=np.float32)
    np.rint(q, out=q)
    q += FLOW_ZERO
    np.clip(q, 1, 255, out=q)
    return q.astype(np.uint8)


def dequantise_flow(q: np.ndarray, bound: float) -> np.ndarray:
    """Codes -> float32 pixels: ``(q - FLOW_ZERO) * (bound / FLOW_STEPS)`` in float32, computed in one
    buffer (the loader's transform calls it per sample; a uint8 -> float32 table is slower)."""
    out = np.subtract(q, np.float32(FLOW_ZERO), dtype=np.float32)
    np.multiply(out, np.float32(bound / FLOW_STEPS), out=out)
    return out


def _npy_bytes(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(a), allow_pickle=False)
    return buf.getvalue()


def _npy_load(b: bytes) -> np.ndarray:
    return np.load(io.BytesIO(b), allow_pickle=False)


# JPEG chroma subsampling of rgb.jpg. 4:4:4 by measurement (docs/performance.md, "rgb.jpg chroma"):
# on the amber turn indicators of synthetic vehicles it is 11.6 dB closer to the crop than 4:2:0,
# for 24 % more bytes; 4:2:0 halves the colour resolution of the cue that signals a lane change.
JPEG_SAMPLINGS = {"444": cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444, "420": cv2.IMWRITE_JPEG_SAMPLING_FACTOR_420}
JPEG_SAMPLING_NAMES = {"444": "4:4:4", "420": "4:2:0"}


def _imencode(ext: str, img: np.ndarray, jpeg_quality: int, jpeg_sampling: str = "444") -> bytes:
    if ext == "jpg":
        params = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality),
                  cv2.IMWRITE_JPEG_SAMPLING_FACTOR, JPEG_SAMPLINGS[jpeg_sampling]]
    else:
        params = [cv2.IMWRITE_PNG_COMPRESSION, 3]
    ok, buf = cv2.imencode("." + ext, img, params)
    if not ok:
        raise ValueError(f"cannot encode {ext} image of shape {img.shape}")
    return buf.tobytes()


def _imdecode(b: bytes, flags: int) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(b, dtype=np.uint8), flags)
    if img is None:
        raise ValueError("member is not a decodable image")
    return img


def encode_rgb(rgb: np.ndarray, codec: str, jpeg_quality: int = 90, jpeg_sampling: str = "444") -> tuple[str, bytes]:
    """(N, S, S, 3) uint8 RGB -> (member name, bytes)."""
    if codec == "npy":
        return "rgb.npy", _npy_bytes(rgb)
    if codec not in RGB_CODECS:
        raise ValueError(f"unknown rgb codec {codec!r}; choose from {RGB_CODECS}")
    n, s, w, _ = rgb.shape
    # BGR for OpenCV; cvtColor on the strip is ~40x faster than a strided numpy channel flip.
    strip = cv2.cvtColor(np.ascontiguousarray(rgb).reshape(n * s, w, 3), cv2.COLOR_RGB2BGR)
    return f"rgb.{codec}", _imencode(codec, strip, jpeg_quality, jpeg_sampling)


def flow_block(field: np.ndarray) -> png.Block:
    """One (S, S, 2) field of codes as its row block of the flow.png strip: x on the left half,
    y on the right. Fields are shared by overlapping windows, so the extractor makes each block
    once (lcprep.format.png)."""
    return png.block(np.concatenate([field[..., 0], field[..., 1]], axis=1))


def encode_flow_codes(
    q: np.ndarray, codec: str, blocks: Sequence[png.Block] | None = None
) -> tuple[str, bytes]:
    """(N-1, S, S, 2) uint8 codes -> (member name, bytes).

    png: one greyscale strip, row block i holding field i. ``blocks``, when given, are
    ``flow_block`` of each field made beforehand (same bytes, no compression here); npy ignores
    them.
    """
    if codec == "npy":
        return "flow.npy", _npy_bytes(q)
    if codec != "png":
        raise ValueError(f"unknown flow codec {codec!r}; choose from {FLOW_CODECS}")
    if blocks is None:
        blocks = [flow_block(f) for f in q]
    elif len(blocks) != len(q):
        raise ValueError(f"{len(blocks)} flow blocks for {len(q)} flow fields")
    return "flow.png", png.assemble(blocks)


def encode_sample(
    key: str,
    rgb: np.ndarray,
    flow_codes: np.ndarray,
    label: int,
    meta: dict[str, Any],
    rgb_codec: str = "jpg",
    flow_codec: str = "npy",
    jpeg_quality: int = 90,
    flow_blocks: Sequence[png.Block] | None = None,
    jpeg_sampling: str = "444",
) -> dict[str, bytes | str]:
    """Members of one sample, ready for a WebDataset TarWriter (``__key__`` included).

    ``flow_blocks``: the fields' ``flow_block``s when already made (png flow only)."""
    if "." in key:
        raise ValueError(f"sample key must not contain dots: {key!r}")
    rgb_name, rgb_bytes = encode_rgb(rgb, rgb_codec, jpeg_quality, jpeg_sampling)
    flow_name, flow_bytes = encode_flow_codes(flow_codes, flow_codec, flow_blocks)
    meta_bytes = json.dumps(meta, sort_keys=True, separators=(",", ":")).encode()
    return {
        "__key__": key,
        rgb_name: rgb_bytes,
        flow_name: flow_bytes,
        "cls": str(int(label)).encode(),
        "json": meta_bytes,
    }


class SampleError(IntegrityError):
    """One sample cannot be used: names the shard, the key and what is wrong (one line)."""

    def __init__(self, shard: str, key: str, why: str):
        self.shard, self.key, self.why = shard, key, why
        super().__init__(f"{shard or '<sample>'}: sample {key!r}: {why}")


# Upper bounds that hold whatever the json of a sample says: the sample json and the manifest are
# checked against their schemas, but a schema allows n_frames = 10**9. A default sample is 20
# frames of 112 px (0.25 Mpx); a decoded member may hold at most this many pixels (x channels).
MAX_PIXELS = 64 * 1024 * 1024
MAX_JSON_BYTES = 1024 * 1024  # a sample json is ~3 KB


def _image_header(data: bytes) -> tuple[str, int, int, int]:
    """(kind, height, width, channels) read from a JPEG's SOF or a PNG's IHDR, without decoding.

    Decoders allocate what the header claims (a 100 KB JPEG can claim 32000 x 32000 px), so the
    claim is checked against the manifest before any decoder sees the bytes."""
    if data.startswith(png.SIGNATURE):
        if len(data) < 33 or data[12:16] != b"IHDR":
            raise ValueError("a PNG without an IHDR chunk")
        w, h = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
        depth, colour = data[24], data[25]
        channels = {0: 1, 2: 3, 4: 2, 6: 4}.get(colour)
        if depth != 8 or channels is None:
            raise ValueError(f"a PNG of bit depth {depth}, colour type {colour} (lcprep writes 8-bit grey or RGB)")
        return "png", h, w, channels
    if data.startswith(b"\xff\xd8"):
        i = 2
        while i + 4 <= len(data):
            if data[i] != 0xFF:
                raise ValueError(f"a JPEG with a bad marker at byte {i}")
            marker = data[i + 1]
            if marker == 0xFF:  # fill byte
                i += 1
                continue
            if marker in (0x01, *range(0xD0, 0xD8)):  # no length field
                i += 2
                continue
            length = int.from_bytes(data[i + 2:i + 4], "big")
            if length < 2:
                raise ValueError(f"a JPEG segment of length {length}")
            if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):  # start of frame
                if i + 10 > len(data):
                    break
                h = int.from_bytes(data[i + 5:i + 7], "big")
                w = int.from_bytes(data[i + 7:i + 9], "big")
                return "jpg", h, w, data[i + 9]
            if marker in (0xDA, 0xD9):  # scan data or end before any frame header
                break
            i += 2 + length
        raise ValueError("a JPEG without a frame header")
    raise ValueError("neither a PNG nor a JPEG")


def _check_image(data: bytes, ext: str, h: int, w: int, channels: tuple[int, ...], what: str) -> None:
    kind, hh, ww, cc = _image_header(data)
    if kind != ext:
        raise ValueError(f"{what} member .{ext} holds a {kind.upper()}")
    if (hh, ww) != (h, w) or cc not in channels:
        raise ValueError(f"{what} image header says {hh}x{ww}x{cc}, the manifest needs {h}x{w}x{channels[0]}")


def _npy_array(data: bytes, shape: tuple[int, ...], what: str) -> np.ndarray:
    """A uint8 .npy of exactly ``shape``, its header read and checked before anything is allocated
    (np.load would allocate what the header claims; a pickled array is refused here, by dtype)."""
    from numpy.lib import format as npf

    f = io.BytesIO(data)
    try:
        version = npf.read_magic(f)
        if version == (1, 0):
            got, fortran, dtype = npf.read_array_header_1_0(f)
        elif version in ((2, 0), (3, 0)):
            got, fortran, dtype = npf.read_array_header_2_0(f)
        else:
            raise ValueError(f"npy version {version}")
    except Exception as exc:  # noqa: BLE001 - numpy's header parser (ast.literal_eval, tokenize) raises
        # SyntaxError, TokenError, ValueError, ... on damaged headers; all mean "not a readable .npy".
        raise ValueError(f"{what} is not a readable .npy "
                         f"({str(exc).splitlines()[0][:120] if str(exc) else type(exc).__name__})") from None
    if dtype.hasobject:
        raise ValueError(f"{what} .npy holds Python objects (a pickle); lcprep never unpickles")
    if dtype != np.uint8 or fortran:
        raise ValueError(f"{what} .npy is {dtype}{' fortran-order' if fortran else ''}, expected uint8")
    if tuple(got) != shape:
        raise ValueError(f"{what} .npy header says shape {tuple(got)}, the manifest needs {shape}")
    if len(data) - f.tell() != math.prod(shape):
        raise ValueError(f"{what} .npy holds {len(data) - f.tell()} data bytes for shape {shape}")
    return np.frombuffer(data, dtype=np.uint8, offset=f.tell()).reshape(shape).copy()


def _member(raw: dict[str, Any], stem: str) -> tuple[str, bytes]:
    for name, value in raw.items():
        if name.startswith(stem + ".") and isinstance(value, bytes | bytearray | memoryview):
            return name.split(".", 1)[1], bytes(value)
    raise ValueError(f"has no {stem}.* member (members: {sorted(map(str, raw))[:8]})")


def _frames_fit(n_frames: int, size: int, what: str) -> None:
    if n_frames * size * size > MAX_PIXELS:
        raise ValueError(f"{what}: {n_frames} frames of {size} px is over lcprep's bound of {MAX_PIXELS} pixels")


def decode_rgb(ext: str, data: bytes, n_frames: int, size: int | None = None) -> np.ndarray:
    """(N, S, S, 3) RGB frames from a member. ``size`` (the manifest's) is checked against the
    image header before decoding; without it the strip's own width is taken (trusted callers)."""
    if ext == "npy":
        if size is None:
            return _npy_load(data)
        _frames_fit(n_frames, size, "rgb")
        return _npy_array(data, (n_frames, size, size, 3), "rgb")
    if ext not in ("jpg", "png"):
        raise ValueError(f"rgb member .{ext} is not a codec lcprep writes")
    if size is not None:
        _frames_fit(n_frames, size, "rgb")
        _check_image(data, ext, n_frames * size, size, (3,), "rgb")
    strip = _imdecode(data, cv2.IMREAD_COLOR)
    h, w, _ = strip.shape
    if h != n_frames * w:
        raise ValueError(f"rgb filmstrip of {h}x{w} does not hold {n_frames} square frames")
    return np.ascontiguousarray(strip[..., ::-1]).reshape(n_frames, w, w, 3)


def decode_flow_codes(ext: str, data: bytes, n_fields: int, size: int | None = None) -> np.ndarray:
    """(N-1, S, S, 2) uint8 flow codes from a member; ``size`` as in :func:`decode_rgb`."""
    if ext == "npy":
        if size is None:
            return _npy_load(data)
        _frames_fit(n_fields, size, "flow")
        return _npy_array(data, (n_fields, size, size, 2), "flow")
    if ext != "png":
        raise ValueError(f"flow member .{ext} is not a codec lcprep writes")
    if size is not None:
        _frames_fit(n_fields, size, "flow")
        _check_image(data, ext, n_fields * size, 2 * size, (1,), "flow")
    strip = _imdecode(data, cv2.IMREAD_UNCHANGED)
    h, w2 = strip.shape[:2]
    w = w2 // 2
    if strip.ndim != 2 or h != n_fields * w or w2 != 2 * w:
        raise ValueError(f"flow filmstrip of shape {strip.shape} does not hold {n_fields} fields")
    fields = strip.reshape(n_fields, w, 2 * w)
    return np.stack([fields[..., :w], fields[..., w:]], axis=-1)


def parse_meta(data: bytes) -> dict[str, Any]:
    """A sample's json member, parsed and checked against schemas/sample.schema.json: one
    ValueError line for bytes that are not JSON, nest too deep, or do not follow the schema."""
    if len(data) > MAX_JSON_BYTES:
        raise ValueError(f"json member of {len(data)} bytes (a sample json is a few KB)")
    try:
        meta = json.loads(data)
    except RecursionError:
        raise ValueError("json member nests too deep") from None
    except (ValueError, UnicodeDecodeError) as exc:
        raise ValueError(f"json member is not JSON ({str(exc)[:80]})") from None
    from lcprep.format.schemas_io import SAMPLE_SCHEMA, schema_errors

    errors = schema_errors(meta, SAMPLE_SCHEMA)
    if errors:
        more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
        raise ValueError(f"json does not follow the sample schema: {errors[0]}{more}")
    return meta


def parse_cls(data: bytes) -> int:
    """The cls member: one ASCII digit 0, 1 or 2. Anything else (7, -1, "abc") is refused: -1
    would otherwise index the flip table and silently train as LLC."""
    text = data.strip()
    if text not in (b"0", b"1", b"2"):
        raise ValueError(f"cls member is {bytes(data[:20])!r}, expected 0, 1 or 2")
    return int(text)


@dataclass
class CodedSample:
    """A sample with its flow still as the stored uint8 codes (``flow_bound`` dequantises them).

    Half the size of a :class:`Sample` and what a reader that picks a few fields needs: codes
    dequantise elementwise, so ``dequantise_flow(flow_codes[i], flow_bound)`` equals
    ``Sample.flow[i]`` exactly. ``pixels=False`` decodes leave rgb and flow_codes empty.
    """

    key: str
    rgb: np.ndarray  # (N, S, S, 3) uint8, RGB order
    flow_codes: np.ndarray  # (N-1, S, S, 2) uint8 codes
    flow_bound: float
    label: int
    meta: dict[str, Any]


def decode_coded(
    raw: dict[str, Any], *, pixels: bool = True, size: int | None = None, n_frames: int | None = None
) -> CodedSample:
    """A raw WebDataset sample -> frames, flow codes, label and metadata (pixels=False: json and
    cls only), with every check of :func:`decode_sample`; any problem is one SampleError."""
    shard = str(raw.get("__url__", "")) if isinstance(raw, dict) else ""
    key = str(raw.get("__key__", "")) if isinstance(raw, dict) else ""
    try:
        if not isinstance(raw, dict):
            raise ValueError(f"a sample is a dict of members, got {type(raw).__name__}")
        meta = parse_meta(_member_exact(raw, "json"))
        n = int(meta["n_frames"])
        s = int(meta["size"])
        if n_frames is not None and n != n_frames:
            raise ValueError(f"json n_frames {n}, expected {n_frames} (the manifest's horizon)")
        if size is not None and s != size:
            raise ValueError(f"json size {s}, expected {size} (the manifest's size)")
        label = parse_cls(_member_exact(raw, "cls"))
        if label != meta["label"]:
            raise ValueError(f"labels disagree: cls {label}, json {meta['label']}")
        bound = float(meta["flow"]["bound"])
        if not pixels:
            empty = np.zeros((0, 0, 0, 0), dtype=np.uint8)
            return CodedSample(key=key, rgb=empty, flow_codes=empty, flow_bound=bound, label=label, meta=meta)
        rgb_ext, rgb_data = _member(raw, "rgb")
        flow_ext, flow_data = _member(raw, "flow")
        rgb = decode_rgb(rgb_ext, rgb_data, n, s)
        q = decode_flow_codes(flow_ext, flow_data, n - 1, s)
    except (ValueError, cv2.error) as exc:
        raise SampleError(shard, key,
                          str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__) from None
    return CodedSample(key=key, rgb=rgb, flow_codes=q, flow_bound=bound, label=label, meta=meta)


def decode_sample(raw: dict[str, Any], *, size: int | None = None, n_frames: int | None = None) -> Sample:
    """A raw WebDataset sample (member name -> bytes) -> arrays, label and metadata.

    Shards are untrusted input, so everything is checked before it is used: the json against the
    sample schema, the cls digit (and that it equals the json's label), the frame count and size
    against the manifest's (``n_frames`` = its horizon, ``size``; without them the json's own,
    bounded by MAX_PIXELS), and every image and npy header against those before decoding. Any
    problem is one :class:`SampleError` naming the shard and key; nothing else is raised.
    """
    c = decode_coded(raw, size=size, n_frames=n_frames)
    return Sample(key=c.key, rgb=c.rgb, flow=dequantise_flow(c.flow_codes, c.flow_bound), label=c.label, meta=c.meta)


def _member_exact(raw: dict[str, Any], name: str) -> bytes:
    value = raw.get(name)
    if not isinstance(value, bytes | bytearray | memoryview):
        raise ValueError(f"has no {name} member")
    return bytes(value)


# -- typed metadata ------------------------------------------------------------------------------
# Every json field has one JSON type in every sample, so column-typed readers (Hugging Face
# `datasets`, Arrow, pandas) infer the same schema from any sample: an NLC sample carries
# NO_EVENT and frames_to_event -1 instead of nulls, and the interpolated frames are a per-frame
# boolean list (never an empty list, whose element type cannot be inferred). The helpers below
# turn these back into None / frame lists for code that wants them.
NO_EVENT: dict[str, Any] = {"type": 0, "type_name": "none", "f0": -1, "fe": -1, "ff": -1, "blinker": 0, "id_l": -1}
NO_FRAMES_TO_EVENT = -1


def event_of(meta: dict[str, Any]) -> dict[str, Any] | None:
    """The sample's lane-change event, or None for an NLC sample (type 0)."""
    ev = meta.get("event")
    return ev if isinstance(ev, dict) and ev.get("type", 0) != 0 else None


def frames_to_event_of(meta: dict[str, Any]) -> int | None:
    """Frames from the window's last frame to the event frame, or None for an NLC sample."""
    fte = meta.get("frames_to_event")
    return fte if isinstance(fte, int) and fte >= 0 else None


def interpolated_frames_of(meta: dict[str, Any]) -> list[int]:
    """Label frames whose box was interpolated over a detection gap."""
    mask = meta.get("interpolated") or []
    first = int(meta.get("first_frame", 0))
    return [first + i for i, v in enumerate(mask) if v]
