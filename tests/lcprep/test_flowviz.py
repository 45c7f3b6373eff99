"""Flow colour images: direction as hue, magnitude as brightness on a fixed scale."""

from __future__ import annotations

import numpy as np
import pytest

from lcprep.mcap.flowviz import colour_wheel, flow_stack_to_rgb, flow_to_rgb


def const(dx: float, dy: float, shape=(4, 4)) -> np.ndarray:
    f = np.zeros(shape + (2,), np.float32)
    f[..., 0], f[..., 1] = dx, dy
    return f


def test_no_motion_is_black() -> None:
    assert flow_to_rgb(const(0, 0)).max() == 0


def test_brightness_is_magnitude_on_a_fixed_scale() -> None:
    half = flow_to_rgb(const(4, 0), max_magnitude=8.0)
    assert half.max() == 128  # 4 / 8 of full brightness
    # A fast region elsewhere in the frame does not dim the slow one (no per-frame normalisation).
    mixed = const(4, 0, (4, 8))
    mixed[:, 4:, 0] = 50.0
    img = flow_to_rgb(mixed, max_magnitude=8.0)
    assert np.array_equal(img[:, :4], half)
    assert img[:, 4:].max() == 255  # saturates beyond the scale


@pytest.mark.parametrize(
    "dx,dy,expect",
    # OpenCV hue of the angle with y pointing down: right red, left cyan, down green-yellow,
    # up blue-violet.
    [(3, 0, (96, 0, 0)), (-3, 0, (0, 96, 96)), (0, 3, (48, 96, 0)), (0, -3, (48, 0, 96))],
)
def test_hue_is_direction(dx: float, dy: float, expect: tuple[int, int, int]) -> None:
    assert tuple(int(v) for v in flow_to_rgb(const(dx, dy), max_magnitude=8.0)[0, 0]) == expect


def test_opposite_directions_differ_and_stack_matches_frames() -> None:
    stack = np.stack([const(2, 1), const(-2, -1)])
    out = flow_stack_to_rgb(stack)
    assert out.shape == (2, 4, 4, 3) and out.dtype == np.uint8
    assert np.array_equal(out[0], flow_to_rgb(stack[0]))
    assert not np.array_equal(out[0], out[1])


def test_wheel_legend() -> None:
    wheel = colour_wheel(33, max_magnitude=8.0)
    assert wheel.shape == (33, 33, 3)
    assert wheel[16, 16].max() == 0  # centre: no motion
    assert wheel[16, 32].max() == 255  # right edge: full magnitude, red
    assert wheel[16, 32, 0] == 255 and wheel[16, 32, 2] < 10


def test_bad_input() -> None:
    with pytest.raises(ValueError, match=r"\(H, W, 2\)"):
        flow_to_rgb(np.zeros((4, 4, 3), np.float32))
    with pytest.raises(ValueError, match="max_magnitude"):
        flow_to_rgb(const(1, 1), max_magnitude=0)
