"""A build root (``lcprep build --out shards``) as lctrain sees it: its datasets by (ROI, TTE).

``lctrain fit shards/`` and ``lctrain eval CKPT shards/`` take either a dataset folder (or URL)
or a build root: with one dataset the root means it, with several ``--roi x3 --tte 20`` picks
one, and without them the error lists what is there. ``lctrain grid`` takes every dataset.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass

from lcprep.errors import ConfigError, MissingInputError
from lcprep.format import exists, find_datasets, is_url, join

_NAME = re.compile(r"^roi-x([0-9]+)/tte-([0-9]+)$")


@dataclass(frozen=True)
class DatasetRef:
    roi: int  # ROI scale k of x{k}
    tte: int
    path: str  # the dataset folder or URL

    @property
    def name(self) -> str:
        return f"roi-x{self.roi}/tte-{self.tte}"


def _must_exist(root: str) -> None:
    if not is_url(root) and not os.path.exists(root):
        raise MissingInputError(f"{root}: no such file or folder (a dataset folder holds manifest.json, a build root "
                                f"roi-x*/tte-*/manifest.json)")


def datasets(root: str) -> list[DatasetRef]:
    """The (ROI, TTE) datasets under a build root, sorted; [] when root is itself one dataset."""
    _must_exist(root)
    refs = []
    for name in find_datasets(root):
        m = _NAME.match(name)
        # build.json may name a dataset that is not (or no longer) there: only manifests count
        if m and exists(join(root, name, "manifest.json")):
            refs.append(DatasetRef(int(m.group(1)), int(m.group(2)), join(root, name)))
    return sorted(refs, key=lambda r: (r.roi, r.tte))


def resolve(root: str, roi: int | None = None, tte: int | None = None) -> str:
    """The one dataset ROOT means: ROOT itself, its only dataset, or the one --roi/--tte pick."""
    _must_exist(root)
    names = find_datasets(root)
    if names == ["."]:
        if roi is not None or tte is not None:
            raise ConfigError(f"{root} is one dataset; --roi and --tte pick a dataset under a build root: drop them")
        return root
    refs = datasets(root)
    if not refs:
        raise MissingInputError(f"{root}: neither a dataset (manifest.json) nor a build root "
                                "(roi-x*/tte-*/manifest.json)")
    picked = [r for r in refs if (roi is None or r.roi == roi) and (tte is None or r.tte == tte)]
    listing = ", ".join(r.name for r in refs)
    if not picked:
        want = " ".join(x for x in (roi is not None and f"--roi x{roi}", tte is not None and f"--tte {tte}") if x)
        raise ConfigError(f"{root} holds no dataset for {want}; it holds {listing}")
    if len(picked) > 1:
        raise ConfigError(f"{root} holds {len(refs)} datasets ({listing}): pick one with --roi and --tte")
    return picked[0].path
