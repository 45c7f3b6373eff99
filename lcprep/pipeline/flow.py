"""Dense optical flow between consecutive grey ROI crops, and its uint8 quantisation.

Flow is computed on the resized ``S x S`` grey crops of one track and scale (so its pixels are at
the stored scale). The default is Farneback with ``config.FARNEBACK_DEFAULTS``; ``dis`` (OpenCV's
DIS, roughly 10x cheaper) is offered for quick builds. Quantisation is ``lcprep.format.sample.quantise_flow``
at a recorded bound; a value counts as *clipped* when ``|v| > bound`` (it saturates to code 1/255).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import cv2
import numpy as np

from lcprep.config import ALGORITHMS, FlowConfig, flow_param_problems
from lcprep.errors import ConfigError
from lcprep.format.sample import FLOW_STEPS, FLOW_ZERO, quantise_flow

FlowFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


def default_params(algorithm: str) -> dict[str, float | int]:
    if algorithm not in ALGORITHMS:
        raise ConfigError(f"--flow: expected one of {sorted(ALGORITHMS)}, got {algorithm!r}")
    return dict(ALGORITHMS[algorithm])


def parse_flow_params(items: Iterable[str], algorithm: str = "farneback") -> dict[str, float | int]:
    """``["winsize=21", "levels=4"]`` -> the algorithm's defaults with those keys replaced.

    Values take the type of the default (int or float); unknown keys are an error naming the
    known ones, so a typo never silently builds with the default.
    """
    params = default_params(algorithm)
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or name not in params:
            raise ConfigError(
                f"--flow-param: expected K=V with K one of {', '.join(params)} ({algorithm}), got {item!r}"
            )
        kind = type(params[name])
        try:
            value = kind(text) if kind is float else int(text)
        except ValueError:
            raise ConfigError(
                f"--flow-param {name}: expected {kind.__name__}, got {text!r}"
            ) from None
        params[name] = value
    problems = flow_param_problems(algorithm, params)
    if problems:
        raise ConfigError(problems[0])
    return params


def flow_function(cfg: FlowConfig) -> FlowFn:
    """A function (prev grey, next grey) -> (H, W, 2) float32 flow in pixels, x then y."""
    p = {**default_params(cfg.algorithm), **cfg.params}
    if cfg.algorithm == "farneback":
        args = (
            float(p["pyr_scale"]),
            int(p["levels"]),
            int(p["winsize"]),
            int(p["iterations"]),
            int(p["poly_n"]),
            float(p["poly_sigma"]),
            int(p["flags"]),
        )

        def farneback(prev: np.ndarray, nxt: np.ndarray) -> np.ndarray:
            return cv2.calcOpticalFlowFarneback(prev, nxt, None, *args)

        return farneback
    dis = cv2.DISOpticalFlow_create(int(p["preset"]))

    def dis_flow(prev: np.ndarray, nxt: np.ndarray) -> np.ndarray:
        return dis.calc(prev, nxt, None)

    return dis_flow


def quantise(flow: np.ndarray, bound: float) -> tuple[np.ndarray, int]:
    """(codes uint8, number of values with |v| > bound): what a sample stores and reports.

    The same codes as ``lcprep.format.sample.quantise_flow`` (a test pins it). Most fields stay within
    the bound: then one min and one max replace the count, and the clip is skipped, since
    ``|v| <= bound`` keeps ``rint(v * 127 / bound)`` within +-127 (codes 1..255) already.
    """
    lo, hi = flow.min(), flow.max()
    # Compared exactly as the count below compares (a NaN fails both and takes the full path).
    if not (lo >= -bound and hi <= bound):
        clipped = int(np.count_nonzero(np.abs(flow) > bound))
        return quantise_flow(flow, bound), clipped
    q = np.multiply(flow, np.float32(FLOW_STEPS / bound), dtype=np.float32)
    np.rint(q, out=q)
    q += FLOW_ZERO
    return q.astype(np.uint8), 0
