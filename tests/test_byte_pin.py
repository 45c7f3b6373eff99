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
        "build.json": "67f257d7db544cc73ec15fb260fc929e5fa3d080079e2b79c5a712e5f3e74b4b",
        "roi-x1/tte-0/manifest.json": "513a14ec9998ddf7c3d5c5b85f1efed3dab76d5d59d8b67e1acdd531ba03478f",
        "roi-x1/tte-0/samples.jsonl": "6b1bbf64afe8a0b5fc232fedcca5179cbae53496edb0fa7c50c686944955359b",
        "roi-x1/tte-0/train-000000.tar": "80df47be0072a09bf13ece26dda48fac8a897e7494b89120a8a88cd840de5353",
        "roi-x1/tte-0/train-000001.tar": "7ff42a17ba003c8f3848ab3486c836c2036a4c4473ddc2032231b439c0824112",
        "roi-x1/tte-0/val-000000.tar": "b7bd6ef2b6265ce0966c1d0b7b8149fd896407661620c1e41f09b061d994c6c9",
        "roi-x1/tte-0/val-000001.tar": "18d63140a5fbe6fdbc4e113db0fc2ba65703f4e8d308b04711e32191c29367fe",
        "roi-x1/tte-10/manifest.json": "9e38c16e183521fac5b1361f7257856de3d75b03150feb4289e73ddc0e93924e",
        "roi-x1/tte-10/samples.jsonl": "304774b2ea244948e48c0184197d1ec6e35712396d90a81ef50ad13759435b1a",
        "roi-x1/tte-10/train-000000.tar": "6f03ea9e41be496c530d81ff15dcf1d33f857af9c9fe6b2ec0d2e4fc483fd037",
        "roi-x1/tte-10/train-000001.tar": "963f3553eb271bf701e0ff2acb9092b9e0f07152c9207a927790415272fd8d37",
        "roi-x1/tte-10/val-000000.tar": "17234cfadc854b200a5ce96cd84021ad47d933008b8d41d8c85b70939108a7fb",
        "roi-x1/tte-10/val-000001.tar": "070fe50a77fdde5b0479a8a9315b5c787ae66eb69ac616803eef1ca6ba4323a3",
        "roi-x3/tte-0/manifest.json": "03a9a5b20e525814ee184169f496aaab73edd802a10c498c2bd1f4c25bf39ef6",
        "roi-x3/tte-0/samples.jsonl": "6b1bbf64afe8a0b5fc232fedcca5179cbae53496edb0fa7c50c686944955359b",
        "roi-x3/tte-0/train-000000.tar": "f99cfcec124c64db5b31ed4f7232bad16f6d8099147bfb8175495f6ac5ae00b3",
        "roi-x3/tte-0/train-000001.tar": "bec83bfc771bf531192ed1880319e22f1eac310c4c755152ba00974f1317016c",
        "roi-x3/tte-0/val-000000.tar": "04f0977f72f744e3f1cae437de337ba82c729b46d6015693b1b8a949845b91f5",
        "roi-x3/tte-0/val-000001.tar": "2a3ab8896c67dc076ef98daff723d4c5f57ccc42296a2fd3df4ea490c45198b8",
        "roi-x3/tte-10/manifest.json": "b31d1a950942e1a27302dd0cf8aeab7cebd4fa0ecd1142e61c24376f734e475b",
        "roi-x3/tte-10/samples.jsonl": "304774b2ea244948e48c0184197d1ec6e35712396d90a81ef50ad13759435b1a",
        "roi-x3/tte-10/train-000000.tar": "8479df27588dce4fd1e0f7b083f7a2044b0bbbe1b1515e4791f70f103fd53847",
        "roi-x3/tte-10/train-000001.tar": "443b28eb9d46464a0a42d21c465135dfae299cfae486ff4c2a235699c73acbfa",
        "roi-x3/tte-10/val-000000.tar": "8d71a334f1071d7b9a3e8ef217041278a017209bd4d85184b96b3f0e380baf09",
        "roi-x3/tte-10/val-000001.tar": "8ca5d7f1c2f9ba7bd038c30a43f13ddf204ba8d520503c3c62c5ee2a4905ab75",
    },
    "npy": {
        "build.json": "9af8f83e240752ca97062c70983e391060722b62eb30cd94bcbadac0c221d120",
        "roi-x2/tte-5/manifest.json": "d58b95c520fa7adfe867430e30b15779ebcf9ddd0dfc8b9cfbb3ec9767e9c5df",
        "roi-x2/tte-5/samples.jsonl": "1e49b62af46e11665091ff912381540f7af01310fc56a88b23c6511996e1ed5c",
        "roi-x2/tte-5/train-000000.tar": "463360ea0f50a9df7b9ec492e90e3b3cd1ad71f75e51abbc60684ea3307ef9b6",
        "roi-x2/tte-5/train-000001.tar": "679948f5ccc28636aa17d4d29f047097b64d67452f06403e7a7d144d20486834",
        "roi-x2/tte-5/val-000000.tar": "8108a9e5b0b58911d299ec91e5ded6648a23b2c1340ea76220a1058f873c432d",
        "roi-x2/tte-5/val-000001.tar": "933bab15b8fe207eec48b51d26ee9a669a31d054d90d25f8fd341215173a0555",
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
