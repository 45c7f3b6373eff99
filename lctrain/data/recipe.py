"""How the checkpoint's training dataset made its inputs, read from the manifest the checkpoint
recorded: what `lctrain predict` must repeat to feed the model what it was trained on.

The dataset's manifest holds its whole build config (ROI scale, crop size, flow algorithm and
parameters, quantisation bound, codecs, frame offset, kept categories, gap filling). Predict builds
its inputs with exactly that config; an option given on the command line that would make them
differently is refused, in one line, instead of silently predicting on other inputs.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from lcprep.config import LEGACY_UNDISTORT_INTERP, RECORDED_WHEN_USED, BuildConfig, FlowConfig
from lcprep.errors import ConfigError, IntegrityError

_TUPLES = ("scales", "ttes", "event_types", "categories")


@dataclass(frozen=True)
class Recipe:
    """The inputs' making: the dataset's build config narrowed to the dataset's one ROI scale."""

    build: BuildConfig
    scale: int
    stored_horizon: int  # frames per stored window (the model reads a suffix of it)
    dataset: str  # e.g. roi-x3/tte-20
    manifest_sha256: str

    @property
    def jpeg(self) -> bool:
        return self.build.rgb_codec == "jpg"

    def describe(self) -> dict[str, Any]:
        """What predict.json records (and what a refusal names)."""
        b = self.build
        return {
            "dataset": self.dataset,
            "manifest_sha256": self.manifest_sha256,
            "roi_scale": self.scale,
            "size": b.size,
            "stored_horizon": self.stored_horizon,
            "flow": {"algorithm": b.flow.algorithm, "params": dict(b.flow.params), "bound": b.flow.bound},
            "rgb_codec": b.rgb_codec,
            "jpeg_quality": b.jpeg_quality if b.rgb_codec == "jpg" else None,
            "flow_codec": b.flow_codec,
            "frame_offset": b.frame_offset,
            "max_gap": b.max_gap,
            "categories": list(b.categories),
            # only when used, as in the manifest: predict.json stays as it was without them
            **{k: getattr(b, k) for k, v in RECORDED_WHEN_USED.items() if getattr(b, k) != v},
        }


def build_config(doc: dict[str, Any], where: str) -> BuildConfig:
    """The BuildConfig a manifest's ``config`` records; unknown or missing keys are refused."""
    cfg = doc.get("config")
    if not isinstance(cfg, dict):
        raise IntegrityError(f"{where}: the dataset manifest has no build config (a manifest written by "
                             "lcprep build has one)")
    known = {f.name for f in dataclasses.fields(BuildConfig)}
    extra = sorted(set(cfg) - known)
    # Options recorded only when used (a manifest without them was built with their defaults).
    missing = sorted(known - set(cfg) - set(RECORDED_WHEN_USED))
    if extra or missing:
        what = (f"options this lcprep does not know: {', '.join(extra)}" if extra
                else f"no {', '.join(missing)}")
        raise IntegrityError(f"{where}: the dataset manifest's build config has {what}; "
                             "predict cannot repeat how its inputs were made")
    try:
        flow = cfg["flow"]
        kw = {k: (tuple(int(x) for x in v) if k in _TUPLES else v) for k, v in cfg.items() if k != "flow"}
        if "undistort_interp" not in kw and legacy_kernel(doc.get("inputs")):
            kw["undistort_interp"] = LEGACY_UNDISTORT_INTERP
        return BuildConfig(**kw, flow=FlowConfig(str(flow["algorithm"]), dict(flow["params"]), float(flow["bound"])))
    except (KeyError, TypeError, ValueError) as exc:
        raise IntegrityError(f"{where}: the dataset manifest's build config is malformed ({exc})") from None


def legacy_kernel(inputs: Any) -> bool:
    """Whether a manifest's inputs say it was built before the remap's kernel was recorded: an
    undistorted drive without a ``kernel``. Unless such a config names the kernel, it was
    LEGACY_UNDISTORT_INTERP, the default of that time."""
    records = inputs if isinstance(inputs, list) else []
    return any(isinstance(r, dict) and isinstance(r.get("undistort"), dict) and r["undistort"].get("apply") is True
               and "kernel" not in r["undistort"] for r in records)


def _check_inputs(b: BuildConfig) -> None:
    """What predict relies on to make pixels (lctrain uses lcprep's pipeline, never its build)."""
    from lcprep.config import FLOW_CODECS, RGB_CODECS
    from lcprep.pipeline import parse_flow_params

    ints = {"size": b.size, "jpeg_quality": b.jpeg_quality, "frame_offset": b.frame_offset, "max_gap": b.max_gap,
            "horizon": b.horizon}
    bad = [k for k, v in ints.items() if not isinstance(v, int) or isinstance(v, bool)]
    if bad:
        raise ConfigError(f"{', '.join(bad)} not integers")
    if b.size < 8 or not 1 <= b.jpeg_quality <= 100:
        raise ConfigError(f"size {b.size} / jpeg_quality {b.jpeg_quality} out of range")
    if b.rgb_codec not in RGB_CODECS or b.flow_codec not in FLOW_CODECS:
        raise ConfigError(f"codecs {b.rgb_codec!r}/{b.flow_codec!r} unknown")
    if not (isinstance(b.flow.bound, float) and b.flow.bound > 0):
        raise ConfigError(f"flow bound {b.flow.bound!r} is not > 0")
    if any(not isinstance(s, int) or not 1 <= s <= 4 for s in b.scales):
        raise ConfigError(f"scales {list(b.scales)} not among 1..4")
    # the recorded parameters must be exactly the algorithm's (names and types)
    parse_flow_params([f"{k}={v}" for k, v in b.flow.params.items()], b.flow.algorithm)


def recipe_from_manifest(doc: dict[str, Any], sha256: str, where: str) -> Recipe:
    """Recipe of a manifest; the manifest's own summary fields must agree with its config."""
    build = build_config(doc, where)
    try:
        _check_inputs(build)
        build.validate()  # lcprep's one config check
    except (ConfigError, TypeError, ValueError) as exc:  # a hostile manifest may hold any JSON types
        raise IntegrityError(f"{where}: the dataset manifest's build config is invalid ({exc})") from None
    scale = doc.get("roi_scale")
    if scale not in build.scales:
        raise IntegrityError(f"{where}: manifest roi_scale {scale!r} is not one of its config's scales "
                             f"{list(build.scales)}")
    if doc.get("size") != build.size or doc.get("horizon") != build.horizon:
        raise IntegrityError(f"{where}: manifest size/horizon {doc.get('size')}/{doc.get('horizon')} disagree with its "
                             f"config's {build.size}/{build.horizon}")
    bound = (doc.get("flow") or {}).get("bound")
    if bound is not None and float(bound) != float(build.flow.bound):
        raise IntegrityError(f"{where}: manifest flow bound {bound} disagrees with its config's {build.flow.bound}")
    build = dataclasses.replace(build, scales=(int(scale),))
    return Recipe(build, int(scale), int(build.horizon), str(doc.get("dataset", "")), sha256)


def recipe_from_checkpoint(state: dict[str, Any], where: str, manifest: str | None = None) -> Recipe:
    """The recipe of the dataset a checkpoint was trained on.

    Checkpoints record the manifest (``dataset_manifest``). For one that does not (written before
    predict existed), ``manifest`` names the dataset's manifest.json; its sha256 must be the one the
    checkpoint recorded.
    """
    sha = str(state.get("manifest_sha256", ""))
    if manifest is not None:
        from lctrain.data.manifest import load_manifest

        info = load_manifest(manifest)
        if sha and info.sha256 != sha:
            raise IntegrityError(f"{manifest}: sha256 {info.sha256[:12]}... is not the manifest {where} was trained "
                                 f"on ({sha[:12]}...)")
        return recipe_from_manifest(info.doc, info.sha256, manifest)
    doc = state.get("dataset_manifest")
    if not isinstance(doc, dict) or not doc:
        raise ConfigError(f"{where}: the checkpoint records no dataset manifest (trained before lctrain predict "
                          "existed); pass --manifest DATASET/manifest.json of the dataset it was trained on")
    return recipe_from_manifest(doc, sha, where)


def refuse_differences(recipe: Recipe, horizon: int, asked: dict[str, Any]) -> None:
    """Options given on the command line must be the ones the inputs are made with: one line names
    the first that differs. ``asked`` maps option name -> value (None = not given)."""
    b = recipe.build
    have: dict[str, Any] = {
        "--roi": recipe.scale,
        "--size": b.size,
        "--flow": b.flow.algorithm,
        "--flow-bound": float(b.flow.bound),
        "--jpeg-quality": b.jpeg_quality if b.rgb_codec == "jpg" else None,
        "--rgb-codec": b.rgb_codec,
        "--frame-offset": b.frame_offset,
        "--horizon": horizon,
    }
    for opt, value in asked.items():
        if value is None:
            continue
        want = have[opt]
        if opt == "--flow-bound":
            value = float(value)
        if value != want:
            shown = f"x{want}" if opt == "--roi" else want
            raise ConfigError(
                f"{opt} {f'x{value}' if opt == '--roi' else value}: the checkpoint was trained on "
                f"{recipe.dataset or 'a dataset'} made with {opt} {shown}; predict makes its inputs exactly as "
                "that dataset did"
            )
