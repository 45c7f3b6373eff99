"""Clip models (framepool, r2plus1d, fused): torchvision's R(2+1)D-18 names, shapes, what the
transform feeds them (the last T frames, mirrored with LLC <-> RLC and the trajectory's lateral
offsets), loading a pretrained file, and a tiny fit -> checkpoint -> eval round trip."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from lcprep.errors import ConfigError
from lctrain.data.transforms import InputSpec, ModelInputs
from lctrain.models import FramePool, FusedNet, r2plus1d_18
from lctrain.models.bundle import (
    ModelConfig,
    PretrainedSpec,
    build_parts,
    fused_probs,
    load_weights,
    part_logits,
    part_loss,
)

BN = ("weight", "bias", "running_mean", "running_var", "num_batches_tracked")


def torchvision_r2plus1d_18_shapes() -> dict[str, tuple[int, ...]]:
    """torchvision.models.video.r2plus1d_18().state_dict() key -> shape (400 classes), written out
    from torchvision's naming: stem.{0,3} convs, stem.{1,4} BNs; per block conv{1,2}.0 is the
    Conv2Plus1D (.0 spatial conv, .1 BN, .3 temporal conv), conv{1,2}.1 its BN; downsample.{0,1};
    the mid-channels are the block's (from its input planes), shared by its two convs."""
    out: dict[str, tuple[int, ...]] = {"stem.0.weight": (45, 3, 1, 7, 7)}
    out |= {f"stem.1.{p}": (45,) if p != "num_batches_tracked" else () for p in BN}
    out["stem.3.weight"] = (64, 45, 3, 1, 1)
    out |= {f"stem.4.{p}": (64,) if p != "num_batches_tracked" else () for p in BN}
    inplanes = 64
    for layer, planes in enumerate((64, 128, 256, 512), start=1):
        for b in range(2):
            pre = f"layer{layer}.{b}."
            block_in = inplanes if b == 0 else planes
            mid = (block_in * planes * 27) // (block_in * 9 + 3 * planes)  # one per block, both convs
            for i in (1, 2):
                cin = block_in if i == 1 else planes
                out[f"{pre}conv{i}.0.0.weight"] = (mid, cin, 1, 3, 3)
                out |= {f"{pre}conv{i}.0.1.{p}": (mid,) if p != "num_batches_tracked" else () for p in BN}
                out[f"{pre}conv{i}.0.3.weight"] = (planes, mid, 3, 1, 1)
                out |= {f"{pre}conv{i}.1.{p}": (planes,) if p != "num_batches_tracked" else () for p in BN}
            if b == 0 and layer > 1:
                out[f"{pre}downsample.0.weight"] = (planes, inplanes, 1, 1, 1)
                out |= {f"{pre}downsample.1.{p}": (planes,) if p != "num_batches_tracked" else () for p in BN}
        inplanes = planes
    return out | {"fc.weight": (400, 512), "fc.bias": (400,)}


def test_r2plus1d_18_state_dict_is_torchvisions():
    net = r2plus1d_18(num_classes=400)
    got = {k: tuple(v.shape) for k, v in net.state_dict().items()}
    assert got == torchvision_r2plus1d_18_shapes()
    assert sum(p.numel() for p in net.parameters()) == 31_505_325  # torchvision's r2plus1d_18


def test_pretrained_kinetics_file_loads_into_r2plus1d_and_the_fused_visual_net(tmp_path):
    torch.manual_seed(1)
    kinetics = r2plus1d_18(num_classes=400).state_dict()
    f = tmp_path / "r2plus1d_18_kinetics.pth"
    torch.save(kinetics, f)
    parts = build_parts(ModelConfig("r2plus1d"))
    notes = load_weights(parts, PretrainedSpec(rgb=str(f)))
    assert "kept own fc.weight, fc.bias" in notes[0]
    assert torch.equal(parts["r2plus1d"].stem[0].weight, kinetics["stem.0.weight"])
    fused = build_parts(ModelConfig("fused", fused_visual="r2plus1d"))
    load_weights(fused, PretrainedSpec(rgb=str(f)))
    assert torch.equal(fused["fused"].visual.layer4[1].conv2[0][3].weight, kinetics["layer4.1.conv2.0.3.weight"])
    with pytest.raises(ConfigError, match="--width must be 1"):
        load_weights(build_parts(ModelConfig("r2plus1d", width=0.25)), PretrainedSpec(rgb=str(f)))
    with pytest.raises(ConfigError, match="R\\(2\\+1\\)D-18 file"):
        load_weights(build_parts(ModelConfig("framepool")), PretrainedSpec(rgb=str(f)))


@pytest.mark.parametrize("frames", [1, 4, 8])
def test_clip_nets_take_b_t_3_s_s_and_give_logits(frames):
    clip = torch.randn(2, frames, 3, 56, 56)
    for net in (r2plus1d_18(width=0.125), FramePool(width=0.25)):
        assert net.eval()(clip).shape == (2, 3)
    fused = FusedNet("framepool", horizon=20, width=0.25, fusion="sum").eval()
    f, v, t = fused(clip, torch.rand(2, 20, 4) + 0.5)
    assert f.shape == v.shape == t.shape == (2, 3)
    assert torch.allclose(f, v + t)


def test_framepool_sees_a_lamp_in_any_frame_and_at_any_place():
    """Max over space, then over time: the same blob gives the same features wherever and
    whenever it is, so a blinking lamp counts in any frame it is lit."""
    torch.manual_seed(0)
    net = FramePool(width=0.25, dropout=0.0).eval()
    base = torch.zeros(1, 6, 3, 64, 64)
    a, b = base.clone(), base.clone()
    a[0, 1, :, 8:16, 8:16] = 3.0  # lit in frame 1, top left
    b[0, 4, :, 40:48, 24:32] = 3.0  # lit in frame 4, elsewhere (same offset modulo the stride 16)
    with torch.no_grad():
        assert torch.allclose(net(a), net(b), atol=1e-5)
        assert not torch.allclose(net(a), net(base), atol=1e-3)


def test_framepool_grid_keeps_which_side_the_lamp_is_on():
    """--clip-pool grid: still any frame (max over time), but a lamp on the left and the same lamp
    on the right give other features, where the global max cannot tell them apart."""
    torch.manual_seed(0)
    base = torch.zeros(1, 6, 3, 64, 64)
    left, right, late = base.clone(), base.clone(), base.clone()
    left[0, 1, :, 24:32, 8:16] = 3.0
    right[0, 1, :, 24:32, 40:48] = 3.0  # same offset modulo the stride 16, other side
    late[0, 4, :, 24:32, 8:16] = 3.0  # the left lamp, lit in another frame
    grid, flat = FramePool(width=0.25, dropout=0.0, pool="grid").eval(), FramePool(width=0.25, dropout=0.0).eval()
    with torch.no_grad():
        assert torch.allclose(grid(left), grid(late), atol=1e-5)
        assert not torch.allclose(grid(left), grid(right), atol=1e-3)
        assert torch.allclose(flat(left), flat(right), atol=1e-5)
    with pytest.raises(ConfigError, match="--clip-pool"):
        FramePool(pool="mean")
    # grid-halves: the same lamp early (frames 0-2) or late (3-5) gives other features; within a half, the same
    halves = FramePool(width=0.25, dropout=0.0, pool="grid-halves").eval()
    early = base.clone()
    early[0, 2, :, 24:32, 8:16] = 3.0
    with torch.no_grad():
        assert torch.allclose(halves(left), halves(early), atol=1e-5)  # frames 1 and 2: the first half
        assert not torch.allclose(halves(left), halves(late), atol=1e-3)  # frame 4: the second half
    from lctrain.fit.config import FitConfig

    with pytest.raises(ConfigError, match="cuts the clip into 2 spans"):
        FitConfig(model="framepool", clip_pool="grid-halves", clip_frames=1)


def _sample(label: int, n: int = 20, size: int = 32, drift: float = 0.0):
    from lcprep.format.sample import Sample

    rng = np.random.default_rng(label)
    rgb = rng.integers(0, 255, (n, size, size, 3), dtype=np.uint8)
    flow = np.zeros((n - 1, size, size, 2), dtype=np.float32)
    boxes = [[100.0 + drift * i, 50.0, 140.0 + drift * i, 80.0] for i in range(n)]
    return Sample("r1d1-v000001-en-f000050", rgb, flow, label, {"boxes": boxes})


@pytest.mark.parametrize("model", ["framepool", "r2plus1d", "fused"])
def test_clip_input_is_the_last_t_frames(model):
    s = _sample(1)
    out = ModelInputs(InputSpec(model, horizon=12, clip_frames=5))(s, np.random.default_rng(0))
    clip = out["spatial"]
    assert clip.shape == (5, 3, 32, 32) and "temporal" not in out
    from lctrain.data.transforms import normalise_rgb

    assert torch.allclose(clip, torch.from_numpy(normalise_rgb(s.rgb[-5:])))
    assert ("trajectory" in out) == (model == "fused")
    with pytest.raises(ConfigError, match="--clip-frames 13"):
        InputSpec(model, horizon=12, clip_frames=13).validate(20)


def test_flip_mirrors_the_clip_and_the_trajectory_together_and_swaps_llc_rlc():
    """A left lane change mirrored is a right one: frames flipped, lateral offsets negated, label
    LLC -> RLC, in one draw for both inputs of the fused model."""
    s = _sample(1, drift=-2.0)  # moving left in the image
    plain = ModelInputs(InputSpec("fused", horizon=12, clip_frames=4))(s, np.random.default_rng(0))
    spec = InputSpec("fused", horizon=12, clip_frames=4, augment=True, crop_scale=(1.0, 1.0), max_shift=0)
    seen = set()
    for seed in range(12):
        out = ModelInputs(spec)(s, np.random.default_rng(seed))
        flipped = out["label"] == 2
        seen.add(flipped)
        assert out["label"] in (1, 2)
        want_clip = torch.flip(plain["spatial"], dims=[-1]) if flipped else plain["spatial"]
        assert torch.allclose(out["spatial"], want_clip)
        sign = -1.0 if flipped else 1.0
        assert torch.allclose(out["trajectory"][:, 0], sign * plain["trajectory"][:, 0])
        assert torch.allclose(out["trajectory"][:, 1:], plain["trajectory"][:, 1:])
    assert seen == {True, False}


def test_flip_swaps_llc_and_rlc_and_keeps_nlc():
    """What the loss sees under the flip: (mirrored clip, RLC) for (clip, LLC); NLC stays NLC."""
    s = _sample(1)
    spec = InputSpec("framepool", horizon=8, clip_frames=4, augment=True, crop_scale=(1.0, 1.0), max_shift=0)
    labels = {ModelInputs(spec)(s, np.random.default_rng(k))["label"] for k in range(10)}
    assert labels == {1, 2}
    assert {ModelInputs(spec)(_sample(0), np.random.default_rng(k))["label"] for k in range(10)} == {0}


def test_fused_loss_trains_both_branches_and_scores_the_fused_logits():
    from lctrain.models.bundle import scored_logits

    parts = build_parts(ModelConfig("fused", width=0.25, horizon=20))
    batch = {"spatial": torch.randn(3, 4, 3, 32, 32), "trajectory": torch.rand(3, 20, 4) + 0.5}
    logits = part_logits("fused", parts["fused"], batch)
    assert len(logits) == 3 and len(scored_logits("fused", logits)) == 1
    loss = part_loss("fused", logits, torch.tensor([0, 1, 2]), None)
    loss.backward()
    net = parts["fused"]
    assert net.visual.fc.weight.grad.abs().sum() > 0 and net.trajectory.net[-1].weight.grad.abs().sum() > 0
    probs = fused_probs(scored_logits("fused", logits))
    assert torch.allclose(probs, torch.softmax(logits[0], 1))


def test_evidence_fusion_adds_only_the_clip_nets_evidence_for_a_lane_change():
    """--fusion evidence: a clip that speaks for NLC leaves the trajectory's logits as they are; one
    that speaks for LLC or RLC adds its margin over NLC to that class; and, since it treats LLC and
    RLC alike, swapping them in both branches swaps them in the fused logits (the flip)."""
    from lctrain.models.video import evidence_fusion

    t = torch.tensor([[2.0, 0.5, -1.0], [0.0, 1.0, 2.0]])
    no_cue = torch.tensor([[3.0, 0.0, -2.0], [1.0, 1.0, 1.0]])
    assert torch.equal(evidence_fusion(no_cue, t), t)
    lamp = torch.tensor([[0.0, 2.5, -1.0], [-1.0, 0.0, 4.0]])
    assert torch.equal(evidence_fusion(lamp, t), torch.tensor([[2.0, 3.0, -1.0], [0.0, 2.0, 7.0]]))
    swap = [0, 2, 1]
    v, tr = torch.randn(5, 3), torch.randn(5, 3)
    assert torch.equal(evidence_fusion(v[:, swap], tr[:, swap]), evidence_fusion(v, tr)[:, swap])

    net = FusedNet("framepool", horizon=20, width=0.25, dropout=0.0, fusion="evidence").eval()
    f, v, t = net(torch.rand(2, 4, 3, 32, 32), torch.rand(2, 20, 4) + 0.5)
    assert torch.equal(f, evidence_fusion(v, t))
    with pytest.raises(ConfigError, match="--fusion"):
        FusedNet("framepool", horizon=20, fusion="max")


def test_fusion_is_recorded_only_when_it_is_evidence_and_comes_back_from_the_checkpoint(tmp_path):
    from lctrain_fixtures import write_dataset

    from lctrain.fit import checkpoint
    from lctrain.fit.config import FitConfig
    from lctrain.fit.evaluate import parts_from_checkpoint
    from lctrain.fit.options import FitOptions
    from lctrain.fit.train import fit

    assert "fusion" not in FitConfig(model="fused", fusion="sum").to_dict()  # as runs from before --fusion
    assert "fusion" not in FitConfig(model="framepool").to_dict()
    assert FitConfig(model="fused").to_dict()["fusion"] == "evidence"  # the default, recorded
    old = FitConfig(model="fused", fusion="sum").to_dict()
    assert FitConfig.from_dict(old).fusion == "sum"  # a fused run from before --fusion summed
    ds = write_dataset(tmp_path / "ds", n_train=8, n_val=6, train_shards=2, val_shards=1, horizon=8, size=32)
    cfg = FitConfig(model="fused", horizon=8, epochs=1, batch_size=4, width=0.125, clip_frames=3)
    fit(cfg, FitOptions(str(ds), str(tmp_path / "run"), workers=0, progress=False))
    state = checkpoint.load(tmp_path / "run" / "best.pt")
    cfg2, parts = parts_from_checkpoint(state, torch.device("cpu"))
    assert cfg2.fusion == "evidence" and parts["fused"].fusion == "evidence"


@pytest.mark.parametrize("model", ["framepool", "r2plus1d", "fused"])
def test_fit_checkpoint_eval_round_trip(tmp_path, model):
    from lctrain_fixtures import write_dataset

    from lctrain.fit import checkpoint
    from lctrain.fit.config import FitConfig
    from lctrain.fit.evaluate import evaluate_checkpoint, parts_from_checkpoint
    from lctrain.fit.options import FitOptions
    from lctrain.fit.train import fit

    ds = write_dataset(tmp_path / "ds", n_train=8, n_val=6, train_shards=2, val_shards=1, horizon=8, size=32)
    cfg = FitConfig(model=model, horizon=8, epochs=1, batch_size=4, width=0.125, clip_frames=3)
    rep = fit(cfg, FitOptions(str(ds), str(tmp_path / "run"), workers=0, progress=False))
    state = checkpoint.load(tmp_path / "run" / "best.pt")
    cfg2, parts = parts_from_checkpoint(state, torch.device("cpu"))
    assert cfg2.model == model and cfg2.clip_frames == 3
    for name, m in parts.items():
        for k, v in m.state_dict().items():
            assert torch.equal(v, state["parts"][name][k])
    again = evaluate_checkpoint(tmp_path / "run" / "best.pt", str(ds), tmp_path / "ev", workers=0, progress=False)
    assert again["metrics"]["confusion_matrix"] == rep["metrics"]["confusion_matrix"]
    assert json.loads((tmp_path / "ev" / "report.json").read_text())["model"] == model


def test_init_from_starts_a_run_from_another_runs_weights(tmp_path):
    from lctrain_fixtures import write_dataset

    from lctrain.data.manifest import load_verified
    from lctrain.fit import checkpoint
    from lctrain.fit.config import FitConfig
    from lctrain.fit.device import resolve_device
    from lctrain.fit.distributed import Dist
    from lctrain.fit.options import FitOptions
    from lctrain.fit.train import Trainer, fit

    ds = write_dataset(tmp_path / "ds", n_train=8, n_val=4, train_shards=2, val_shards=1, horizon=8, size=32)
    base = FitConfig(model="framepool", horizon=8, epochs=1, batch_size=4, width=0.125, clip_frames=3)
    opts = FitOptions(str(ds), str(tmp_path / "a"), workers=0, progress=False)
    fit(base, opts)
    src = checkpoint.load(tmp_path / "a" / "best.pt")["parts"]["framepool"]
    t = Trainer(base.with_(seed=5, init_from=str(tmp_path / "a" / "best.pt")), opts.with_(out=str(tmp_path / "b")),
                load_verified(str(ds)), resolve_device("cpu"), Dist())
    for k, v in t.parts["framepool"].state_dict().items():
        assert torch.equal(v, src[k])
    assert any("weights from" in n for n in t.notes)


def test_fused_run_starts_from_its_experts_and_records_its_sources(tmp_path):
    """--init-from a framepool run and a trajectory run: the fused model's branches start from
    them (a late fusion of experts); a run of another model is one line, not a traceback."""
    from lctrain_fixtures import write_dataset

    from lctrain.data.manifest import load_verified
    from lctrain.fit import checkpoint
    from lctrain.fit.config import FitConfig
    from lctrain.fit.device import resolve_device
    from lctrain.fit.distributed import Dist
    from lctrain.fit.options import FitOptions
    from lctrain.fit.train import Trainer, fit

    ds = write_dataset(tmp_path / "ds", n_train=8, n_val=4, train_shards=2, val_shards=1, horizon=8, size=32)
    base = FitConfig(model="framepool", horizon=8, epochs=1, batch_size=4, width=0.125, clip_frames=3,
                     clip_pool="grid")
    opts = FitOptions(str(ds), str(tmp_path / "fp"), workers=0, progress=False)
    fit(base, opts)
    # fused keeps its MLP at width 1
    fit(base.with_(model="trajectory", width=1.0), opts.with_(out=str(tmp_path / "traj")))
    runs = (str(tmp_path / "fp" / "best.pt"), str(tmp_path / "traj" / "best.pt"))
    t = Trainer(base.with_(model="fused", init_from=runs), opts.with_(out=str(tmp_path / "fused")),
                load_verified(str(ds)), resolve_device("cpu"), Dist())
    fused = t.parts["fused"]
    for branch, src, name in ((fused.visual, runs[0], "framepool"), (fused.trajectory, runs[1], "trajectory")):
        want = checkpoint.load(src)["parts"][name]
        assert all(torch.equal(v, want[k]) for k, v in branch.state_dict().items())
    assert sum("branch from" in n for n in t.notes) == 2
    assert t.state(0)["config"]["init_from"] == list(runs)
    assert FitConfig.from_dict(t.state(0)["config"]).init_from == runs
    # runs recorded before these options: init_from None, no clip_pool (a global max)
    old = {**t.state(0)["config"], "init_from": None}
    del old["clip_pool"]
    checkpoint.check_config(old)
    assert FitConfig.from_dict(old).init_from == () and FitConfig.from_dict(old).clip_pool == "global"
    with pytest.raises(ConfigError, match="a trajectory run cannot start a framepool run"):
        Trainer(base.with_(init_from=runs[1]), opts.with_(out=str(tmp_path / "x")), load_verified(str(ds)),
                resolve_device("cpu"), Dist())
    with pytest.raises(Exception, match="does not fit"):  # a global-pool clip net into a grid one
        fit(base.with_(clip_pool="global"), opts.with_(out=str(tmp_path / "fp-global")))
        Trainer(base.with_(init_from=str(tmp_path / "fp-global" / "best.pt")), opts.with_(out=str(tmp_path / "y")),
                load_verified(str(ds)), resolve_device("cpu"), Dist())
