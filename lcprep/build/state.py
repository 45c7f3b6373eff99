"""A build's state in OUT (``OUT/.work/state.json``) and the one way to claim OUT for a build.

Both a local build (lcprep.build.local) and the tasks of a statically split build (lcprep.build.tasks) claim
OUT with :func:`claim`: a finished identical build is a no-op, a different one is refused (or
cleared with ``overwrite``), an unfinished one is resumed when its state matches. The state records
what ``--resume`` (and a split build's other tasks) must match: config, inputs, chunking.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, field, replace
from typing import Any

from lcprep.config import BuildConfig
from lcprep.errors import ConfigError
from lcprep.format.names import BUILD_JSON, STATE, WORK, dataset_name
from lcprep.format.store import read_build_json
from lcprep.io.atomic import remove_temp_files
from lcprep.io.jsonio import json_bytes, plain
from lcprep.io.lock import LOCK_NAMES
from lcprep.io.store import Store, open_store

INPUTS = "inputs"  # OUT/.work/inputs: local cache of drives read from a URL
UNITS = "units"  # OUT/.work/units: unit blobs and their commit markers


@dataclass(frozen=True)
class BuildState:
    """What OUT/.work/state.json records (its JSON form is :meth:`to_dict`)."""

    config: dict[str, Any]  # BuildConfig.to_dict(), as JSON reads it back
    config_fingerprint: str
    inputs: list[dict[str, Any]]
    chunk_frames: int
    datasets: list[str] = field(default_factory=list)

    @classmethod
    def of(cls, config: BuildConfig, inputs: list[dict[str, Any]], chunk_frames: int) -> BuildState:
        return cls(
            config=plain(config.to_dict()),
            config_fingerprint=config.fingerprint(),
            inputs=plain(inputs),
            chunk_frames=int(chunk_frames),
            datasets=[dataset_name(s, t) for s in config.scales for t in config.ttes],
        )

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> BuildState:
        return cls(
            config=dict(d.get("config", {})),
            config_fingerprint=str(d.get("config_fingerprint", "")),
            inputs=list(d.get("inputs", [])),
            chunk_frames=int(d.get("chunk_frames", 0)),
            datasets=list(d.get("datasets", [])),
        )

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def to_bytes(self) -> bytes:
        return json_bytes(self.to_dict())

    def build_config(self) -> BuildConfig:
        return BuildConfig.from_dict(self.config)


def config_difference(old: Mapping[str, Any], new: Mapping[str, Any], prefix: str = "") -> list[str]:
    """Human lines ``horizon: 40 (in OUT) != 20 (now)`` for every differing leaf."""
    out = []
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k), new.get(k)
        name = f"{prefix}{k}"
        if isinstance(a, dict) and isinstance(b, dict):
            out += config_difference(a, b, name + ".")
        elif a != b:
            out.append(f"{name}: {json.dumps(a)} (in OUT) != {json.dumps(b)} (now)")
    return out


def _clear(store: Store, datasets: Iterable[str]) -> None:
    for d in datasets:
        store.remove_tree(d, prune_parent=True)
    store.remove(BUILD_JSON)
    _clear_work(store.child(WORK))


def _clear_work(work: Store) -> None:
    # The input cache of a remote SRC survives: it holds the same objects whatever the config.
    for name in work.names():
        if name != INPUTS:
            work.remove_tree(name)


def _holds_other_than_work(store: Store) -> bool:
    return any(
        n != WORK or set(store.child(WORK).names()) - {INPUTS} for n in store.names() if n not in LOCK_NAMES
    )


def claim(
    out: str | Store, state: BuildState, *, resume: bool, overwrite: bool, shared: bool = False
) -> tuple[BuildState, bool]:
    """Check OUT (a folder, a URL or a store) against this build and claim it.

    Returns (the state to build with, whether OUT already holds this build finished). A resumed
    build takes the chunking recorded in OUT. ``shared``: one of K tasks of a split build that may
    claim OUT at the same moment: nothing is ever deleted, an unfinished build is always joined
    (it must match), and state.json is written only when absent (every task writes the same bytes).
    """
    store = open_store(out)
    where = store.location
    state_name = f"{WORK}/{STATE}"
    finished = store.size(BUILD_JSON) is not None
    old_bytes = None if finished else store.read_bytes(state_name)
    if finished:
        done = read_build_json(where)
        same = done.get("config_fingerprint") == state.config_fingerprint and done.get("inputs") == state.inputs
        if shared:
            if same:
                return state, True
            raise ConfigError(f"{where} holds a finished build with a different config or inputs; choose another --out")
        if same and not overwrite:
            # The same build again (with or without --resume) is a no-op, as rerunning a finished
            # job should be; --overwrite forces the work. A build killed between build.json and
            # its clean-up leaves .work behind: remove it.
            store.remove_tree(WORK)
            return state, True
        if not same and not overwrite:
            diff = config_difference(done.get("config", {}), state.config)
            if done.get("inputs") != state.inputs:
                diff.append("inputs differ (drives or file contents)")
            raise ConfigError(
                f"{where} holds a finished build with a different config ({'; '.join(diff[:4])}); "
                "pass --overwrite to replace it"
            )
        _clear(store, done.get("datasets", []))
    elif old_bytes is not None:
        old = json.loads(old_bytes)
        same = old.get("config_fingerprint") == state.config_fingerprint
        if shared:
            if not same:
                raise ConfigError(f"{where} holds an unfinished build with a different config; every task needs "
                                  "the same options")
            if old.get("inputs") != state.inputs:
                raise ConfigError(f"{where}: the inputs differ from those of the build's other tasks (drives "
                                  "or file contents)")
            state = replace(state, chunk_frames=int(old.get("chunk_frames", state.chunk_frames)))
            store.makedirs(f"{WORK}/{UNITS}")
            return state, False
        if resume:
            if not same:
                diff = config_difference(old.get("config", {}), state.config)
                raise ConfigError(f"--resume: the unfinished build in {where} has a different config: "
                                  f"{'; '.join(diff)}")
            if old.get("inputs") != state.inputs:
                raise ConfigError(f"--resume: the inputs changed since the unfinished build in {where} started")
            state = replace(state, chunk_frames=int(old.get("chunk_frames", state.chunk_frames)))
            if not store.remote:  # an object store holds no temp objects: uploads are whole or absent
                remove_temp_files(where)
            return state, False
        if not same and not overwrite:
            diff = config_difference(old.get("config", {}), state.config)
            raise ConfigError(
                f"{where} holds an unfinished build with a different config ({'; '.join(diff[:4])}); "
                "pass --resume with the same options, or --overwrite"
            )
        _clear(store, old.get("datasets", []))
    elif _holds_other_than_work(store) if not shared else any(n != WORK and n not in LOCK_NAMES for n in store.names()):
        raise ConfigError(f"{where} is not empty and holds no lcprep build; choose a new or empty --out folder")
    store.makedirs(f"{WORK}/{UNITS}")
    store.write_bytes(state_name, state.to_bytes())
    store.sync(WORK)
    store.sync()
    return state, False
