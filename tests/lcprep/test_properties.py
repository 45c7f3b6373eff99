"""Property-based tests (hypothesis): the PREVENTION text parsers and ``decode_sample`` on
arbitrary input raise nothing but the project's own errors (LcprepError: one line, exit 2).

Inputs are of two kinds: arbitrary bytes, and valid files with a few hostile edits (a token
replaced by a huge, negative, non-finite, non-ASCII or malformed one, a line dropped or doubled,
bytes inserted), which reach far deeper into each parser than random bytes do. The example
counts are set by the ``LCPREP_FUZZ_EXAMPLES`` environment variable (default 60 per property,
which keeps the suite fast; docs/reliability.md gives the counts of a long run).
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from lctrain_fixtures import sample_meta

from lcprep.errors import LcprepError
from lcprep.format.sample import SampleError, decode_sample, encode_sample, quantise_flow
from lcprep.prevention import (
    read_camera_log,
    read_detections,
    read_extrinsics,
    read_intrinsics,
    read_labels,
    read_lane_changes,
    read_transform,
)

EXAMPLES = int(os.environ.get("LCPREP_FUZZ_EXAMPLES", "60"))
SETTINGS = settings(max_examples=EXAMPLES, deadline=None, derandomize=EXAMPLES <= 60,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

SEEDS = {
    "detections": (read_detections, "".join(
        f"{f} {t} 3 {40 + f}.00 80.00 {80 + f}.00 110.00 0.99 4 {40 + f} 80 {80 + f} 80 {80 + f} 110 {40 + f} 110\n"
        for f in range(4) for t in (1, 2))),
    "lane_changes": (read_lane_changes, "-00001 000001 000003 000050 000060 000070 000001\n"
                                        "-00001 000002 000004 000080 000090 000100 000000\n"),
    "labels": (read_labels, "1.2000000e+01 3.0000000e+00 1.5e+02 2.0e+01 4.0e+01 3.0e+01 1.7e+02 3.5e+01\n"),
    "intrinsics": (read_intrinsics, "ImageSize 1920 600\nIntrinsicParams 1000.5 0.1 960 1001 300\n"
                                    "DistortionCoefficients -0.1 0.01 0.001 0.0002 0.0003\n"),
    "extrinsics": (read_extrinsics, "R 0 -1 0 1 0 0 0 0 1\nt 1.5 -2 0.25\n"),
    "transform": (read_transform, " ".join(["1", "0", "0", "0.5", "0", "1", "0", "0.6", "0", "0", "1", "0.7",
                                            "0", "0", "0", "1"]) + "\n"),
    "camera_log": (read_camera_log, "0 0 1553594402123456 1553594402133456\n1 1 18446744073709551615 0\n"),
}

HOSTILE_TOKENS = ["-1", "0", "-0", "99999999999999999999", "-2147483649", "2147483648", "1e308", "1e999",
                  "nan", "inf", "-inf", "1.5", ".", "-", "+", "0x10", "1_0", "١", "é", "", "1e", "--1",
                  "4294967296", "18446744073709551616", "\t", "\x00", "000001", "1.0e+01", "3e-400"]


@st.composite
def edited(draw, text: str) -> bytes:
    """``text`` with 1-4 hostile edits."""
    lines = text.splitlines(keepends=True)
    for _ in range(draw(st.integers(1, 4))):
        if not lines:
            lines = [draw(st.text(max_size=40)) + "\n"]
        i = draw(st.integers(0, len(lines) - 1))
        kind = draw(st.sampled_from(["token", "token", "token", "drop", "dup", "insert", "cut"]))
        if kind == "token":
            toks = lines[i].split(" ")
            j = draw(st.integers(0, len(toks) - 1))
            toks[j] = draw(st.sampled_from(HOSTILE_TOKENS) | st.text(max_size=6))
            lines[i] = " ".join(toks)
        elif kind == "drop":
            del lines[i]
        elif kind == "dup":
            lines.insert(i, lines[i])
        elif kind == "insert":
            pos = draw(st.integers(0, len(lines[i])))
            lines[i] = lines[i][:pos] + draw(st.text(max_size=8)) + lines[i][pos:]
        else:
            lines[i] = lines[i][: draw(st.integers(0, len(lines[i])))]
    return "".join(lines).encode("utf-8", "surrogatepass")


_TMP = Path(tempfile.mkdtemp(prefix="lcprep-fuzz-"))


def _parse(name: str, data: bytes) -> None:
    fn, _ = SEEDS[name]
    path = _TMP / f"{name}.txt"
    path.write_bytes(data)
    try:
        fn(path)
    except LcprepError as exc:
        assert str(exc) and "\n" not in str(exc).strip(), repr(exc)  # one line


@pytest.mark.parametrize("name", sorted(SEEDS))
def test_seed_files_parse(name):
    fn, text = SEEDS[name]
    path = _TMP / f"seed-{name}.txt"
    path.write_text(text)
    fn(path)


@pytest.mark.parametrize("name", sorted(SEEDS))
@SETTINGS
@given(data=st.data())
def test_text_parsers_raise_only_project_errors_on_edited_files(name, data):
    _parse(name, data.draw(edited(SEEDS[name][1])))


@pytest.mark.parametrize("name", sorted(SEEDS))
@SETTINGS
@given(blob=st.binary(max_size=512))
def test_text_parsers_raise_only_project_errors_on_arbitrary_bytes(name, blob):
    _parse(name, blob)


# ------------------------------------------------------------------------- decode_sample
N, S = 3, 8


def _good(rgb_codec: str, flow_codec: str) -> dict:
    rng = np.random.default_rng(1)
    key = "r1d1-v000001-en-f000100"
    rgb = rng.integers(0, 256, (N, S, S, 3), dtype=np.uint8)
    flow = quantise_flow(rng.normal(0, 2, (N - 1, S, S, 2)).astype(np.float32), 20.0)
    meta = sample_meta(key, 0, "train", N, S, last=100, rgb_codec=rgb_codec, flow_codec=flow_codec)
    return encode_sample(key, rgb, flow, 0, meta, rgb_codec=rgb_codec, flow_codec=flow_codec)


GOOD = {c: _good(*c) for c in (("jpg", "npy"), ("png", "png"), ("npy", "npy"))}


def _decode(raw: dict) -> None:
    for kw in ({"size": S, "n_frames": N}, {}):
        try:
            decode_sample(raw, **kw)
        except SampleError as exc:
            assert "\n" not in str(exc) and exc.key == raw.get("__key__", ""), repr(exc)


@st.composite
def flipped(draw, data: bytes) -> bytes:
    """``data`` with a few bytes overwritten, inserted or cut (a header field, a length...)."""
    b = bytearray(data)
    for _ in range(draw(st.integers(1, 6))):
        kind = draw(st.sampled_from(["set", "set", "insert", "cut"]))
        i = draw(st.integers(0, max(0, len(b) - 1)))
        if kind == "set" and b:
            b[i] = draw(st.integers(0, 255))
        elif kind == "insert":
            b[i:i] = draw(st.binary(min_size=1, max_size=8))
        else:
            del b[i:i + draw(st.integers(1, 64))]
    return bytes(b)


@SETTINGS
@given(codecs=st.sampled_from(sorted(GOOD)), member=st.sampled_from(["rgb", "flow", "cls", "json"]),
       data=st.data())
def test_decode_sample_raises_only_sample_errors_on_damaged_members(codecs, member, data):
    raw = dict(GOOD[codecs])
    name = next(k for k in raw if k == member or k.startswith(member + "."))
    raw[name] = data.draw(flipped(raw[name]) | st.binary(max_size=256))
    _decode(raw)


JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats(allow_nan=False) | st.text(max_size=10),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12,
)


@SETTINGS
@given(codecs=st.sampled_from(sorted(GOOD)), field=st.sampled_from(
    ["n_frames", "size", "label", "flow", "codecs", "key", "boxes", "event", "frames_to_event", "horizon"]),
       value=JSON_VALUES)
def test_decode_sample_raises_only_sample_errors_on_ill_typed_json(codecs, field, value):
    raw = dict(GOOD[codecs])
    meta = json.loads(raw["json"])
    meta[field] = value
    raw["json"] = json.dumps(meta).encode()
    _decode(raw)


@SETTINGS
@given(members=st.dictionaries(st.sampled_from(["__key__", "json", "cls", "rgb.jpg", "rgb.png", "rgb.npy",
                                                "flow.npy", "flow.png", "rgb.exe"]),
                               st.binary(max_size=128) | st.text(max_size=8) | st.none() | st.integers(),
                               max_size=6))
def test_decode_sample_on_arbitrary_member_dicts(members):
    try:
        decode_sample(members, size=S, n_frames=N)
    except SampleError as exc:
        assert "\n" not in str(exc)
