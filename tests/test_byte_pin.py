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
        "build.json": "2049742834956afb766c2c316a2fca147a86a3965923dfdc84647b119516704e",
        "roi-x1/tte-0/manifest.json": "92bfbc48203654ff924d8d9186d97dab7e69ca190239689f81078289d5baca59",
        "roi-x1/tte-0/samples.jsonl": "6b1bbf64afe8a0b5fc232fedcca5179cbae53496edb0fa7c50c686944955359b",
        "roi-x1/tte-0/train-000000.tar": "54cc930f2089e87c63ff1619c297387c0a2734b50b6b68fa0b7ded5e70d111ae",
        "roi-x1/tte-0/train-000001.tar": "da26018ec49ddd5f4ba95a24e4a1969cb1c9e24b7a878a8b299aaf2a54deedc7",
        "roi-x1/tte-0/val-000000.tar": "a119dbab270a8ef7742fa6fba6b336c96bbeccec60e3ef533323f6d3ab450f76",
        "roi-x1/tte-0/val-000001.tar": "0d324ce0d5de799a4db370dbe0bbe96d0d860c87e82aa581a8d883a0c31c60a3",
        "roi-x1/tte-10/manifest.json": "2395c85247cf2b510f635a7a41f3ad3011f326d0499b5f91ef9b94520d90acec",
        "roi-x1/tte-10/samples.jsonl": "304774b2ea244948e48c0184197d1ec6e35712396d90a81ef50ad13759435b1a",
        "roi-x1/tte-10/train-000000.tar": "29c60334a9586c57515097e10bd56a8585da819c53e0ffb74a597e7139ddf42b",
        "roi-x1/tte-10/train-000001.tar": "c7e361ea1bdec20c3796281346296e70365398eb86d1941f9439389f774c4a13",
        "roi-x1/tte-10/val-000000.tar": "5b2d0783c591a2c82fc47cf650daa72fd058b1e3620dac0a187ff9b986073246",
        "roi-x1/tte-10/val-000001.tar": "8f6312a9cdea0ae98f65e2fceae7c1bb75e0f102c3d3e7b741806a8d755a5641",
        "roi-x3/tte-0/manifest.json": "bd9b3deb1d57b55a7d44ae7efd56e5bd866ca39f120c8d3fadd6b6c53c6d3496",
        "roi-x3/tte-0/samples.jsonl": "6b1bbf64afe8a0b5fc232fedcca5179cbae53496edb0fa7c50c686944955359b",
        "roi-x3/tte-0/train-000000.tar": "8bce0bbfd44c5ba882ed6bac61579b4fa7b361b9fe62adb52d5306125d50e74b",
        "roi-x3/tte-0/train-000001.tar": "a14a33f4442fc83554060f203ef52415537e11ff9a96efbec4ff26601c6b3efc",
        "roi-x3/tte-0/val-000000.tar": "885abc0b6b20417816e376295b98f55b9130631271e283a161a30cf7f9477ee9",
        "roi-x3/tte-0/val-000001.tar": "bc5bea2e9d42ada9b9e122df6b5daca22b0a5d6e5abbf2c5e988b4e9a10b3f1d",
        "roi-x3/tte-10/manifest.json": "808048935c4d08284f674fd1c768808e3a35a27bf6db076cd6926c6ef37acc1c",
        "roi-x3/tte-10/samples.jsonl": "304774b2ea244948e48c0184197d1ec6e35712396d90a81ef50ad13759435b1a",
        "roi-x3/tte-10/train-000000.tar": "bb017f5c5c7692d467bcc5b37f92aa20c8d411aed871e6f32f4d76b9c5185efb",
        "roi-x3/tte-10/train-000001.tar": "7f15c2aea88aedefca9f060fd2b5ed0ef47b9ff54bb7114ea484e05ba53d8357",
        "roi-x3/tte-10/val-000000.tar": "0ec723fc3d68ec064b9eab0a1d42329d77ad51ce9f3c93e10520848f81a0a2d6",
        "roi-x3/tte-10/val-000001.tar": "97e600650590b8fd6feec12ce8c05eba4dbcb81a0ba2ca844266c05eb2de2a52",
    },
    "npy": {
        "build.json": "f683ca8c551675a501a4b8ed5191379c0006d53a4d7249594eacf1074baf0364",
        "roi-x2/tte-5/manifest.json": "24e917554e9407b5ff264d0f5b4120e3c37c3b3459ff50b156b9bb3f94b01ce5",
        "roi-x2/tte-5/samples.jsonl": "1e49b62af46e11665091ff912381540f7af01310fc56a88b23c6511996e1ed5c",
        "roi-x2/tte-5/train-000000.tar": "eac56161e745fe4dbef8a140327dbafc1f9c5950ae2e9772e55d161629f4cda5",
        "roi-x2/tte-5/train-000001.tar": "94f53f6a2d063f140483310433c7d1da25a9680c7e3795add07b475048a84feb",
        "roi-x2/tte-5/val-000000.tar": "5085d4cc1d32913a1a84bea0eee40a2a7e494154e3ca8412b000a5b661676997",
        "roi-x2/tte-5/val-000001.tar": "6b1f62eb8139dd8b283b1fb23e269d5511d488ebc7eecc155e73eb923243611a",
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
