"""Flow computation, parameters and quantisation (lcprep.pipeline.flow)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from lcprep.config import FARNEBACK_DEFAULTS, FlowConfig
from lcprep.errors import ConfigError
from lcprep.format.sample import dequantise_flow
from lcprep.pipeline.flow import flow_function, parse_flow_params, quantise


def texture(seed: int = 0, size: int = 112) -> np.ndarray:
    rng = np.random.default_rng(seed)
    noise = rng.integers(0, 255, (size // 4, size // 4), dtype=np.uint8)
    return cv2.GaussianBlur(cv2.resize(noise, (size, size), interpolation=cv2.INTER_CUBIC), (5, 5), 1.0)


def test_flow_params_override_keeps_types_and_defaults():
    p = parse_flow_params(["winsize=21", "pyr_scale=0.4"])
    assert p["winsize"] == 21 and isinstance(p["winsize"], int)
    assert p["pyr_scale"] == 0.4 and isinstance(p["pyr_scale"], float)
    assert p["levels"] == FARNEBACK_DEFAULTS["levels"]


@pytest.mark.parametrize("item", ["winsiz=21", "winsize", "winsize=abc", "poly_n=6", "pyr_scale=1.5"])
def test_bad_flow_params_are_config_errors_naming_the_text(item):
    with pytest.raises(ConfigError) as exc:
        parse_flow_params([item])
    assert item.split("=")[0] in str(exc.value)


def test_unknown_algorithm_is_refused():
    with pytest.raises(ConfigError, match="--flow"):
        parse_flow_params([], "tvl1")


def test_farneback_recovers_a_known_shift_and_uses_the_given_params():
    a = texture()
    b = np.roll(a, (2, 1), axis=(0, 1))  # content moves +1 px in x, +2 px in y
    flow = flow_function(FlowConfig())(a, b)
    inner = flow[20:-20, 20:-20]
    assert flow.shape == (112, 112, 2) and flow.dtype == np.float32
    assert inner[..., 0].mean() == pytest.approx(1.0, abs=0.15)
    assert inner[..., 1].mean() == pytest.approx(2.0, abs=0.15)
    direct = cv2.calcOpticalFlowFarneback(a, b, None, 0.5, 3, 15, 3, 5, 1.2, 0)
    np.testing.assert_array_equal(flow, direct)
    other = flow_function(FlowConfig(params=parse_flow_params(["winsize=25"])))(a, b)
    assert not np.array_equal(other, flow)


def test_dis_is_available_as_a_cheaper_algorithm():
    a = texture(1)
    b = np.roll(a, 1, axis=1)
    flow = flow_function(FlowConfig(algorithm="dis", params={"preset": 1}))(a, b)
    assert flow[30:-30, 30:-30, 0].mean() == pytest.approx(1.0, abs=0.25)


def test_quantise_counts_clipped_values_and_roundtrips_within_a_step():
    f = np.array([[[0.0, 19.9], [-25.0, 40.0]]], np.float32)
    codes, clipped = quantise(f, 20.0)
    assert clipped == 2
    assert codes.dtype == np.uint8 and codes[0, 0, 0] == 128 and codes[0, 1, 0] == 1 and codes[0, 1, 1] == 255
    back = dequantise_flow(codes, 20.0)
    assert abs(back[0, 0, 1] - 19.9) <= 20.0 / 127 / 2 + 1e-6


@pytest.mark.parametrize("bound", [20.0, 7.3, 0.1])
def test_quantise_equals_the_sample_encoding_with_and_without_clipped_values(bound):
    # quantise takes a shortcut when nothing exceeds the bound: the codes and the count must be
    # exactly those of lcprep.format.sample.quantise_flow and |v| > bound, including ties and the edges.
    from lcprep.format.sample import FLOW_STEPS, quantise_flow

    rng = np.random.default_rng(7)
    k = np.float32(FLOW_STEPS / bound)
    ties = (np.arange(-127, 127, dtype=np.float32) + np.float32(0.5)) / k  # v * k lands on x.5
    edges = np.array([bound, -bound, np.nextafter(np.float32(bound), np.float32(np.inf))], np.float32)
    cases = []
    for scale in (0.3, 0.999, 1.5):
        f = (rng.uniform(-1, 1, (112, 112, 2)) * bound * scale).astype(np.float32)
        f.reshape(-1)[: ties.size] = ties
        cases.append(f)
    inside = cases[0].copy()
    inside.reshape(-1)[-2:] = edges[:2]
    beyond = cases[0].copy()
    beyond.reshape(-1)[-3:] = edges
    for f in (*cases, inside, beyond):
        codes, clipped = quantise(f, bound)
        assert codes.dtype == np.uint8 and codes.shape == f.shape
        np.testing.assert_array_equal(codes, quantise_flow(f, bound))
        assert clipped == int(np.count_nonzero(np.abs(f) > bound))
    assert quantise(inside, bound)[1] == 0 and quantise(beyond, bound)[1] == 1
