"""The bytes of a small synthetic build are pinned: a refactor must leave every output identical.

A change that alters output bytes on purpose updates PINNED in its own commit and says why. The
pin covers build.json, every manifest, samples.jsonl and shard of one hand-made drive built at two
scales and two TTEs (jpg + png, and the npy/png pair at one scale), so both codecs and the shared
crops/flow across TTEs are covered.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
from minidrive import write_mini_drive

pytestmark = pytest.mark.slow


def _digests(out: Path) -> dict[str, str]:
    return {
        p.relative_to(out).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(out.rglob("*"))
        if p.is_file()
    }


def _build(tmp_path: Path, **overrides) -> dict[str, str]:
    from lcprep.build import build
    from lcprep.config import BuildConfig

    src = tmp_path / "src"
    if not src.exists():
        write_mini_drive(src, 1, 1, n_frames=60, width=160, height=100, seed=3)
        write_mini_drive(src, 2, 1, n_frames=60, width=160, height=100, seed=4)
    cfg = BuildConfig(horizon=6, nlc_stride=8, size=32, min_shards=2, val_fraction=0.5, **overrides)
    out = tmp_path / ("out-" + "-".join(f"{k}" for k in sorted(overrides)))
    build([src], out, cfg, workers=1)
    return _digests(out)


PINNED: dict[str, dict[str, str]] = {
    "jpg": {
        "build.json": "6a3be045b3dc9e2f72c69475f4ebf0cbea702b95046c7cc9e7c954a7965afbaa",
        "roi-x1/tte-0/manifest.json": "0f7c7c87af6e0b6b25ca3939f1c4d4e60ba7288700b533a882f686cbdf790f49",
        "roi-x1/tte-0/samples.jsonl": "6b1bbf64afe8a0b5fc232fedcca5179cbae53496edb0fa7c50c686944955359b",
        "roi-x1/tte-0/train-000000.tar": "c840cc43f7cc062835a4cd6809e967d1de37e477ca1253d26c5172b2bf2e92d4",
        "roi-x1/tte-0/train-000001.tar": "9484a52654abab9e1724b58cc74a92b9e999575e319a82dbd2d8472b61b0ddfe",
        "roi-x1/tte-0/val-000000.tar": "3d2ae6b8a2a8f4ab96fe91ae47a6f97506b65541813d1933bc1fe1f935d838f9",
        "roi-x1/tte-0/val-000001.tar": "31fb5118c4b0e878332ba5edb95147d5b27703a332aab2688a9a62dc7bb84808",
        "roi-x1/tte-10/manifest.json": "2b2e07abfb4c45b571699b9a0a516e85a214ad4a8336ab224f0843d1392d11e9",
        "roi-x1/tte-10/samples.jsonl": "304774b2ea244948e48c0184197d1ec6e35712396d90a81ef50ad13759435b1a",
        "roi-x1/tte-10/train-000000.tar": "db91b3e235eb8a73e26fe13e885c3d17e5ee89bb76e0bb93a946f51824186a68",
        "roi-x1/tte-10/train-000001.tar": "3f800f0c27c407769e658c923f35742750c7150f556f49890c2b4bd13c91d841",
        "roi-x1/tte-10/val-000000.tar": "1cead7eca3ea3dd1b9157d44b53997fe1342b7e304c7232bb61c8b675a6ef8ab",
        "roi-x1/tte-10/val-000001.tar": "9cafd30dcadef101c5eb9d4ac808974ee16eec9003ec079c46b5e1ff98ffe27d",
        "roi-x3/tte-0/manifest.json": "711ba5ca782bf63a8d4b4cdd348b52ec9d21694fd1ac5d964f6c2036e48a5a84",
        "roi-x3/tte-0/samples.jsonl": "6b1bbf64afe8a0b5fc232fedcca5179cbae53496edb0fa7c50c686944955359b",
        "roi-x3/tte-0/train-000000.tar": "0d95b9ad63bda3b1145aa2765142e6f9cb81097e110543b0ebfc7be3dccae57c",
        "roi-x3/tte-0/train-000001.tar": "d774808f04437ed0eafb8d1c06c9bc3d2d847cf7c1a3b873d30ebcd8deecb7a6",
        "roi-x3/tte-0/val-000000.tar": "e870bd34469cdbada47a5d35b3ce7ad36403593774665782486630499b476f39",
        "roi-x3/tte-0/val-000001.tar": "2957d0958531b06722044d85b64a6632d3d6270b86b29edf2d4d39c8d7b3f16d",
        "roi-x3/tte-10/manifest.json": "91059a391395721bf8294d6022c554080f37682c951257f3db1b878703efd5ff",
        "roi-x3/tte-10/samples.jsonl": "304774b2ea244948e48c0184197d1ec6e35712396d90a81ef50ad13759435b1a",
        "roi-x3/tte-10/train-000000.tar": "f34da7cbb641c3837247c16e087cec326b90894f95196e9b866bbefe808854ad",
        "roi-x3/tte-10/train-000001.tar": "b83cfa7a0fb14b0df72be303261f7fb4440520fcf8ce616f918c4e8d6cc8530e",
        "roi-x3/tte-10/val-000000.tar": "e13ec2ef8c02cbf066f676130931902822088c9a33d83851b172e8caed00c74b",
        "roi-x3/tte-10/val-000001.tar": "8bd6898a4238ba370ca502ae310e001add02bc2a88c47e85dc34207f9c707a98",
    },
    "npy": {
        "build.json": "6281756fbaac2bff732e3e3ee1dcc086f0399f62c7b010277caa6b63b1c74e9b",
        "roi-x2/tte-5/manifest.json": "7405b7ac62e1bad68a369fe0c6a9c6f3a04fa444e7a5e8e0c14565548cb1ae1a",
        "roi-x2/tte-5/samples.jsonl": "1e49b62af46e11665091ff912381540f7af01310fc56a88b23c6511996e1ed5c",
        "roi-x2/tte-5/train-000000.tar": "def1fefddad822e1f28967d1ae5eab80c7a77a0d1d09ba417ff75cd0e3e06866",
        "roi-x2/tte-5/train-000001.tar": "7de402699b1e05386bedc5ce3f2c7945be37c123a5960d124f1f5c333637c592",
        "roi-x2/tte-5/val-000000.tar": "f139cba34305ddddfec7edf3928a96f43445af129cb2b65d893ad20b09bcea4d",
        "roi-x2/tte-5/val-000001.tar": "ca111e0cc0e1b22446c24971df8a1a26ab77b0bb8778944e5ae288535f54b7f3",
    },
}


def test_build_bytes_are_pinned(tmp_path):
    got = {
        "jpg": _build(tmp_path, scales=(1, 3), ttes=(0, 10)),
        "npy": _build(tmp_path, scales=(2,), ttes=(5,), rgb_codec="npy", flow_codec="npy"),
    }
    for run, files in PINNED.items():
        assert sorted(got[run]) == sorted(files), f"{run}: files differ"
        changed = [name for name in files if got[run][name] != files[name]]
        assert changed == [], f"{run}: bytes changed in {changed}"
