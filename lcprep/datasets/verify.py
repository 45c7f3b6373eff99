"""``lcprep verify``: recheck a build root (every dataset, and build.json) or one dataset folder
against manifests, pins and schemas (the per-dataset checks are :mod:`lcprep.datasets.check`). A remote
root is copied first (:func:`lcprep.datasets.share.local_copy`) and the copy is checked.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from lcprep.config import ALGORITHMS, BuildConfig
from lcprep.datasets.check import BUILD_KEYS, OPTIONAL_BUILD_KEYS, Finding, Report, verify_dataset
from lcprep.datasets.share import local_copy
from lcprep.errors import LcprepError, MissingInputError
from lcprep.format.names import BUILD_JSON, DATASET_RE, MANIFEST, STATE, WORK
from lcprep.format.records import manifest_pin
from lcprep.format.store import find_datasets, read_build_json
from lcprep.io.jsonio import read_json
from lcprep.io.urls import exists, filesystem, is_local_fs, is_url, join, read_bytes


def verify(root: str | Path, progress: bool = False, cache: str | Path | None = None) -> Report:
    """Check a build root (every dataset under it, and build.json) or one dataset folder.

    A remote ``root`` (``s3://``, ``https://``, ...) is first copied, manifest first, into
    ``cache`` (a temporary folder when None) by :func:`lcprep.datasets.share.local_copy`; the copy is checked.
    """
    root = str(root)
    if is_url(root) and not is_local_fs(filesystem(root)[0]):
        if not exists(join(root, MANIFEST)) and not exists(join(root, BUILD_JSON)):
            # Nothing a copy could be made from (a copy goes by manifest.json or build.json): a root
            # whose build never finished is judged in place, as an interrupted local root is.
            return _unfinished_remote_root(root)
        with local_copy(root, cache, progress=progress) as local:
            report = verify(local, progress)
        report.root = root
        return report
    if not exists(root):
        raise MissingInputError(f"{root}: no such folder")
    report = Report(root)
    names = find_datasets(root)
    state = _interrupted_state(root) if names != ["."] else None
    if not names and state is None:
        raise MissingInputError(f"{root}: no dataset found (no manifest.json, no build.json)")
    build = None
    if names != ["."] and exists(join(root, BUILD_JSON)):
        try:
            build = read_build_json(root, confine=False)  # names are checked below, one finding each
        except LcprepError as exc:
            report.findings.append(Finding("", BUILD_JSON, "", str(exc)))
        else:
            missing = sorted(set(BUILD_KEYS) - set(build))
            extra = sorted(set(build) - set(BUILD_KEYS) - set(OPTIONAL_BUILD_KEYS))
            if missing or extra:
                report.findings.append(Finding("", BUILD_JSON, "", f"fields missing {missing}, unexpected {extra}"))
            listed = build.get("datasets")
            if not isinstance(listed, list):
                report.findings.append(Finding("", BUILD_JSON, "",
                                               f"datasets is {str(listed)[:60]!r}, expected a list"))
                build["datasets"] = []
            _note_lens_opencv(report, build)
            for d in build["datasets"]:
                if not isinstance(d, str) or not DATASET_RE.match(d):
                    # find_datasets never returns it: a name outside roi-x*/tte-* is not followed
                    report.findings.append(Finding("", BUILD_JSON, "", f"dataset name {str(d)[:80]!r} is not a "
                                                   "folder roi-xK/tte-T under the build root; not followed"))
    if names != ["."]:
        _check_complete(report, root, names, build, state)
    for name in names:
        loc = root if name == "." else join(root, name)
        if not exists(join(loc, MANIFEST)):
            if not report.incomplete:  # build.json lists it, and says the build finished
                report.findings.append(Finding(name, MANIFEST, "", "missing, although build.json lists it"))
            continue
        findings, shards, samples, manifest = verify_dataset(loc, name, progress)
        report.datasets.append(name)
        report.findings.extend(findings)
        report.shards += shards
        report.samples += samples
        _warn_failed_inputs(report, name, manifest)
        if build is not None:
            if name not in build.get("datasets", []):
                report.findings.append(Finding(name, BUILD_JSON, "", "dataset not listed in build.json"))
            if manifest.get("config_fingerprint") != build.get("config_fingerprint"):
                report.findings.append(Finding(name, MANIFEST, "", "config_fingerprint differs from build.json"))
            _check_pin(report, build, name, loc)
    return report


def _note_lens_opencv(report: Report, build: dict) -> None:
    """A warning when drives were undistorted under another remap than this OpenCV's (OpenCV 5
    changed cubic, and float maps of either kernel): a rebuild here would give other pixels for them
    (nothing else in the build depends on it). A drive recorded with the linear kernel was remapped
    with fixed-point maps, whose bilinear pixels are the same on every OpenCV."""
    import cv2

    from lcprep.prevention.undistort import remap_family

    inputs = build.get("inputs") if isinstance(build.get("inputs"), list) else []
    lens = [i for i in inputs
            if isinstance(i, dict) and isinstance(i.get("undistort"), dict) and i["undistort"].get("apply")
            and i["undistort"].get("kernel") != "linear"]
    versions = build.get("versions") if isinstance(build.get("versions"), dict) else {}
    built = str(versions.get("opencv", "unknown"))
    if lens and remap_family(built) != remap_family(cv2.__version__):
        report.warnings.append(
            f"warning: {BUILD_JSON}: {len(lens)} drive(s) were undistorted with OpenCV {built} (remap "
            f"{remap_family(built)}); this is OpenCV {cv2.__version__} ({remap_family(cv2.__version__)}), so a rebuild "
            "here would give their crops other pixels (a few grey levels; docs/performance.md); other "
            "bytes are the same")


def _unfinished_remote_root(root: str) -> Report:
    names, state = find_datasets(root), _interrupted_state(root)
    if not names and state is None:
        raise MissingInputError(f"{root}: no dataset found (no manifest.json, no build.json)")
    report = Report(root)
    _check_complete(report, root, names, None, state)
    return report


def _interrupted_state(root: str) -> dict | None:
    """OUT/.work/state.json of a build that has not finished (its config and planned datasets);
    {} when .work/ is there without a readable state, None when there is no .work/."""
    if not exists(join(root, WORK)):
        return None
    try:
        state = read_json(join(root, WORK, STATE))
    except LcprepError:
        return {}
    return state if isinstance(state, dict) else {}


def _check_complete(report: Report, root: str, names: list[str], build: dict | None, state: dict | None) -> None:
    """A build root is complete when build.json is there (written after every manifest), no .work/
    is left (removed after build.json), and every dataset build.json lists has its manifest."""
    has_build = exists(join(root, BUILD_JSON))
    if not has_build:
        report.incomplete.append(f"no {BUILD_JSON} (written last, when every dataset is done)")
    if state is not None:
        report.incomplete.append(f"{WORK}/ is still there (removed only once the build finished)")
    planned = (build or {}).get("datasets") or (state or {}).get("datasets") or []
    done = [n for n in names if exists(join(root, n, MANIFEST))]
    missing = [d for d in planned if isinstance(d, str) and d not in done]
    if missing:
        report.incomplete.append(f"{len(missing)} of {len(planned)} dataset(s) without manifest.json: "
                                 f"{', '.join(missing[:6])}{' ...' if len(missing) > 6 else ''}")
    if report.incomplete:
        report.resume = resume_command(root, state or {})


# Fields named differently on the command line (``lcprep build``), and the flow block's options.
_OPTION_OF = {"scales": "roi", "ttes": "tte"}


def resume_command(out: str, state: Mapping[str, Any]) -> str:
    """The ``lcprep build ... --resume`` line that completes the interrupted build in ``out``:
    every option whose value differs from the default, from its state.json. The sources are not
    recorded as given (inputs are paths under each SRC), so they stay ``SRC...``."""
    config = state.get("config")
    if not isinstance(config, dict):
        return f"lcprep build SRC... --out {out} --resume (with the options of the interrupted build)"
    default = BuildConfig().to_dict()
    words = ["lcprep", "build", "SRC...", "--out", out]
    for name, value in config.items():
        if name == "flow" or name not in default or value == default[name] or (
            isinstance(value, list) and tuple(value) == tuple(default[name])
        ):
            continue
        option = f"--{_OPTION_OF.get(name, name).replace('_', '-')}"
        if isinstance(value, bool):  # a flag: given when set
            words += [option] if value else []
            continue
        if isinstance(value, list):
            value = ",".join(f"x{v}" if name == "scales" else str(v) for v in value)
        words += [option, str(value)]
    flow, flow_default = config.get("flow") or {}, default["flow"]
    if isinstance(flow, dict):
        if flow.get("algorithm", flow_default["algorithm"]) != flow_default["algorithm"]:
            words += ["--flow", str(flow["algorithm"])]
        if flow.get("bound", flow_default["bound"]) != flow_default["bound"]:
            words += ["--flow-bound", str(flow["bound"])]
        base = ALGORITHMS.get(str(flow.get("algorithm")), {})
        for k, v in sorted((flow.get("params") or {}).items()):
            if base.get(k) != v:
                words += ["--flow-param", f"{k}={v}"]
    return " ".join(words + ["--resume"])


def _check_pin(report: Report, build: dict, name: str, loc: str) -> None:
    """The dataset's manifest.json against the size and sha256 build.json pins for it: a manifest
    replaced after the build (re-signed to match changed shards) is caught at the root."""
    pins = build.get("manifests")
    if pins is None:
        old = f"warning: {BUILD_JSON} pins no manifest hashes (written by an older lcprep)"
        if old not in report.warnings:
            report.warnings.append(old)
        return
    pin = pins.get(name) if isinstance(pins, dict) else None
    if not isinstance(pin, dict) or not isinstance(pin.get("sha256"), str):
        report.findings.append(Finding(name, BUILD_JSON, "", f"no manifest pin (bytes, sha256) for {name}"))
        return
    data = read_bytes(join(loc, MANIFEST))
    got = manifest_pin(data)
    if got != {"bytes": pin.get("bytes"), "sha256": pin["sha256"]}:
        report.findings.append(Finding(
            name, MANIFEST, "",
            f"{got['bytes']} bytes with sha256 {got['sha256']}, but {BUILD_JSON} pins {pin.get('bytes')} bytes "
            f"with sha256 {pin['sha256']}: the manifest changed after the build",
        ))


def _warn_failed_inputs(report: Report, name: str, manifest: dict) -> None:
    """One warning line per dataset that a --keep-going build wrote without some drives."""
    failed = (manifest or {}).get("failed_inputs") or []
    if not isinstance(failed, list):
        return  # the schema check has reported it
    drives = [str(f.get("drive")) for f in failed if isinstance(f, dict)]
    if drives:
        report.warnings.append(
            f"warning: {name}: built without {len(drives)} failed drive(s): {', '.join(drives)} "
            "(failed_inputs in its manifest)"
        )
