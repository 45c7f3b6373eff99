"""Model inputs: flow stacks, sampling over the horizon, and augmentation with a known answer."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from lctrain_fixtures import pattern

from lcprep.format.sample import Sample
from lctrain.data.transforms import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    InputSpec,
    ModelInputs,
    anchor_frames,
    augment,
    crop_box,
    field_indices,
    hflip,
    stack_flow,
)


def _sample(label: int, n: int = 20, size: int = 32, seed: int = 0, flow_noise: float = 0.0) -> Sample:
    rgb, flow = pattern(label, n, size, np.random.default_rng(seed), noise=0.0, flow_noise=flow_noise)
    return Sample(key="k", rgb=rgb, flow=flow, label=label, meta={})


def _flip_seed(spec: InputSpec, want_flip: bool) -> int:
    """A seed whose single augmentation draw flips (or not): found by trying the augmentation."""
    s = _sample(1)
    for seed in range(100):
        _, _, label = augment(s.rgb[:1], s.flow[:1], 1, spec, np.random.default_rng(seed))
        if (label == 2) == want_flip:
            return seed
    raise AssertionError("no seed found")


def test_flip_turns_a_left_change_into_the_right_change():
    spec = InputSpec("disjoint", horizon=20, augment=True, crop_scale=(1.0, 1.0))
    seed = _flip_seed(spec, want_flip=True)
    flipped = ModelInputs(spec)(_sample(1), np.random.default_rng(seed))
    plain = ModelInputs(InputSpec("disjoint", horizon=20))
    right = plain(_sample(2), np.random.default_rng(0))
    assert flipped["label"] == 2  # LLC -> RLC
    # The mirrored LLC sample is exactly the RLC sample: bar mirrored, flow x negated and mirrored.
    assert torch.allclose(flipped["spatial"], right["spatial"], atol=1e-6)
    assert torch.allclose(flipped["temporal"], right["temporal"], atol=1e-5)
    # NLC stays NLC under the same draw.
    assert ModelInputs(spec)(_sample(0), np.random.default_rng(seed))["label"] == 0


def test_no_flip_draw_leaves_sample_and_label_alone():
    spec = InputSpec("disjoint", horizon=20, augment=True, crop_scale=(1.0, 1.0))
    seed = _flip_seed(spec, want_flip=False)
    a = ModelInputs(spec)(_sample(1), np.random.default_rng(seed))
    b = ModelInputs(InputSpec("disjoint", horizon=20))(_sample(1), np.random.default_rng(0))
    assert a["label"] == 1
    assert torch.equal(a["temporal"], b["temporal"]) and torch.equal(a["spatial"], b["spatial"])


def test_crop_scale_rescales_flow_with_the_image():
    flow = np.ones((1, 32, 32, 2), np.float32)
    rgb = np.zeros((1, 32, 32, 3), np.uint8)
    spec = InputSpec("disjoint", augment=True, crop_scale=(0.5, 0.5), flip=False)
    _, out, label = augment(rgb, flow, 1, spec, np.random.default_rng(0))
    assert out.shape == (1, 32, 32, 2) and label == 1
    assert np.allclose(out, 2.0)  # a 16-px crop shown at 32 px doubles displacements


def test_flow_stack_alternates_x_y_and_subtracts_each_fields_mean():
    rng = np.random.default_rng(0)
    fields = rng.normal(3.0, 1.0, size=(4, 8, 8, 2)).astype(np.float32)
    st = stack_flow(fields)
    assert st.shape == (8, 8, 8)
    assert np.allclose(st.reshape(8, -1).mean(axis=1), 0, atol=1e-5)
    assert np.allclose(st[2], fields[1, ..., 0] - fields[1, ..., 0].mean(), atol=1e-5)  # x of field 1
    assert np.allclose(st[3], fields[1, ..., 1] - fields[1, ..., 1].mean(), atol=1e-5)  # y of field 1


def test_fields_and_anchors_are_spread_over_the_horizon():
    assert field_indices(19, 10).tolist() == [0, 2, 4, 6, 8, 10, 12, 14, 16, 18]
    assert field_indices(39, 10)[[0, -1]].tolist() == [0, 38]
    a = anchor_frames(20, 5, 10)
    assert a[0] == 10 and a[-1] == 19 and len(a) == 5


@pytest.mark.parametrize("horizon", [20, 30, 40])
def test_input_shapes_per_model(horizon):
    s = _sample(1, n=40, size=112, flow_noise=0.1)
    rng = np.random.default_rng(0)
    two = ModelInputs(InputSpec("disjoint", horizon=horizon))(s, rng)
    assert two["spatial"].shape == (3, 112, 112) and two["temporal"].shape == (20, 112, 112)
    mul = ModelInputs(InputSpec("multiplier", horizon=horizon, frames=5))(s, rng)
    assert mul["spatial"].shape == (5, 3, 112, 112) and mul["temporal"].shape == (5, 20, 112, 112)
    assert "temporal" not in ModelInputs(InputSpec("spatial", horizon=horizon))(s, rng)
    assert "spatial" not in ModelInputs(InputSpec("temporal", horizon=horizon))(s, rng)


def test_spatial_input_is_the_last_frame_normalised():
    s = _sample(0, n=20)
    s.rgb[-1] = 255
    x = ModelInputs(InputSpec("spatial", horizon=20))(s, np.random.default_rng(0))["spatial"]
    expect = (1.0 - IMAGENET_MEAN) / IMAGENET_STD
    assert np.allclose(x[:, 0, 0].numpy(), expect, atol=1e-5)


def test_multiplier_stack_ends_at_its_anchor_frame():
    n, size = 20, 16
    rgb = np.zeros((n, size, size, 3), np.uint8)
    flow = np.zeros((n - 1, size, size, 2), np.float32)
    for j in range(n - 1):
        flow[j, :, : size // 2, 0] = j  # a left/right split survives mean subtraction
    s = Sample("k", rgb, flow, 0, {})
    out = ModelInputs(InputSpec("multiplier", horizon=n, frames=2, flow_fields=4))(s, np.random.default_rng(0))
    t = out["temporal"]  # (2, 8, S, S); anchors 4 and 19 -> fields 0..3 and 15..18
    amp = (t[:, 0::2, 0, 0] - t[:, 0::2, 0, -1]).numpy()
    assert np.allclose(amp, [[0, 1, 2, 3], [15, 16, 17, 18]])


def test_crop_box_stays_centred_within_max_shift():
    size = 112
    for seed in range(200):
        rng = np.random.default_rng(seed)
        scale = rng.uniform(0.5, 1.0)
        x0, y0, side = crop_box(size, scale, 4, rng)
        centre = (size - side) // 2
        assert abs(x0 - centre) <= 4 and abs(y0 - centre) <= 4
        assert x0 >= 0 and x0 + side <= size and y0 >= 0 and y0 + side <= size
    # No shift: exactly centred; a shift >= S: anywhere in the image (the former random crop).
    assert {crop_box(size, 0.75, 0, np.random.default_rng(s))[:2] for s in range(20)} == {(14, 14)}
    xs = {crop_box(size, 0.75, size, np.random.default_rng(s))[0] for s in range(400)}
    assert min(xs) == 0 and max(xs) == size - 84


def _marker(size: int = 112) -> tuple[np.ndarray, np.ndarray]:
    rgb = np.zeros((1, size, size, 3), np.uint8)
    c = size // 2
    rgb[0, c - 1 : c + 1, c - 1 : c + 1] = 255  # a 2x2 dot on the centre (the vehicle's)
    return rgb, np.zeros((1, size, size, 2), np.float32)


@pytest.mark.parametrize("flip", [False, True])
def test_augmentation_keeps_the_vehicle_centred(flip):
    rgb, flow = _marker()
    spec = InputSpec("disjoint", augment=True, flip=flip)  # defaults: scale 0.8..1, shift <= 4 px
    worst = 0.0
    for seed in range(60):
        out, _, _ = augment(rgb, flow, 0, spec, np.random.default_rng(seed))
        ys, xs = np.nonzero(out[0, :, :, 0] > 64)
        cy, cx = ys.mean(), xs.mean()
        worst = max(worst, abs(cx - 55.5), abs(cy - 55.5))
    assert worst <= 4 / 0.8 + 1  # a 4 px shift of the crop, magnified by at most 1 / 0.8
    anywhere = InputSpec("disjoint", augment=True, flip=False, crop_scale=(0.66, 0.66), max_shift=112)
    far = max(
        abs(np.nonzero(augment(rgb, flow, 0, anywhere, np.random.default_rng(s))[0][0, :, :, 0] > 64)[1].mean() - 55.5)
        for s in range(60)
    )
    assert far > 15  # the former crop placed anywhere moves it by up to 0.17 S / 0.66 ~ 29 px


def test_hflip_mirrors_negates_flow_x_keeps_y_and_swaps_lane_changes():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (2, 8, 8, 3)).astype(np.uint8)
    flow = rng.normal(size=(3, 8, 8, 2)).astype(np.float32)
    before = flow.copy()
    for label, want in ((0, 0), (1, 2), (2, 1)):
        r, f, lab = hflip(rgb, flow, label)
        assert lab == want
        assert np.array_equal(r, rgb[:, :, ::-1])
        assert np.array_equal(f[..., 0], -flow[:, :, ::-1, 0])
        assert np.array_equal(f[..., 1], flow[:, :, ::-1, 1])
    assert np.array_equal(flow, before)  # the input is not modified in place
