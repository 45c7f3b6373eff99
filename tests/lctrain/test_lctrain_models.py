"""Models: torchvision-compatible ResNet-50 keys, shapes at 112x112, gating and temporal conv."""

from __future__ import annotations

import pytest
import torch

from lctrain.models import (
    Bottleneck,
    DisjointTwoStream,
    ResNet,
    SpatioTemporalMultiplier,
    TemporalConv,
    cnn_m_2048,
    cross_modality_conv1,
    load_pretrained,
    resnet50,
)

BN = ("weight", "bias", "running_mean", "running_var", "num_batches_tracked")


def torchvision_resnet50_keys() -> list[str]:
    """torchvision.models.resnet50().state_dict() keys, in order (written out from its naming)."""
    keys = ["conv1.weight"] + [f"bn1.{p}" for p in BN]
    for layer, blocks in enumerate((3, 4, 6, 3), start=1):
        for b in range(blocks):
            pre = f"layer{layer}.{b}."
            for i in (1, 2, 3):
                keys += [f"{pre}conv{i}.weight"] + [f"{pre}bn{i}.{p}" for p in BN]
            if b == 0:
                keys += [f"{pre}downsample.0.weight"] + [f"{pre}downsample.1.{p}" for p in BN]
    return keys + ["fc.weight", "fc.bias"]


def test_resnet50_state_dict_matches_torchvision():
    net = resnet50(num_classes=1000)
    sd = net.state_dict()
    assert list(sd) == torchvision_resnet50_keys()
    assert sum(p.numel() for p in net.parameters()) == 25_557_032  # torchvision's resnet50
    assert sd["layer1.0.conv1.weight"].shape == (64, 64, 1, 1)
    assert sd["layer2.0.conv2.weight"].shape == (128, 128, 3, 3)  # v1.5: stride on the 3x3
    assert sd["layer4.2.conv3.weight"].shape == (2048, 512, 1, 1)
    assert net.layer2[0].conv2.stride == (2, 2) and net.layer2[0].conv1.stride == (1, 1)


def test_pretrained_imagenet_file_loads_with_own_classifier_and_cross_modality(tmp_path):
    imagenet = resnet50(num_classes=1000).state_dict()
    rgb = resnet50(num_classes=3)
    assert load_pretrained(rgb, imagenet, "in.pth") == ["fc.weight", "fc.bias"]
    assert torch.equal(rgb.state_dict()["layer3.1.conv2.weight"], imagenet["layer3.1.conv2.weight"])
    flow = resnet50(in_channels=20, num_classes=3)
    load_pretrained(flow, imagenet, "in.pth", cross_modality=True)
    w = flow.conv1.weight
    assert w.shape == (64, 20, 7, 7)
    assert torch.allclose(w[:, 7], imagenet["conv1.weight"].mean(dim=1))
    assert torch.equal(cross_modality_conv1(imagenet["conv1.weight"], 20), w.detach())
    from lcprep.errors import ConfigError

    with pytest.raises(ConfigError, match="conv1.weight has shape"):
        load_pretrained(resnet50(in_channels=20), imagenet, "in.pth")
    with pytest.raises(ConfigError, match="missing"):
        load_pretrained(resnet50(), {"conv1.weight": imagenet["conv1.weight"]}, "bad.pth")


def test_cnn_m_2048_at_112():
    spatial = cnn_m_2048(3)
    temporal = cnn_m_2048(20, lrn2=False)
    assert spatial.feature_size == 3 * 3 * 512
    assert [m.out_channels for m in spatial.features if isinstance(m, torch.nn.Conv2d)] == [96, 256, 512, 512, 512]
    assert [m.out_features for m in spatial.classifier if isinstance(m, torch.nn.Linear)] == [4096, 2048, 3]
    lrn = [type(m).__name__ for m in temporal.features].count("LocalResponseNorm")
    assert lrn == 1  # the temporal stream drops the second normalisation
    assert spatial(torch.zeros(2, 3, 112, 112)).shape == (2, 3)
    assert temporal(torch.zeros(2, 20, 112, 112)).shape == (2, 3)
    fused = DisjointTwoStream(width=0.25).eval()(torch.randn(2, 3, 112, 112), torch.randn(2, 20, 112, 112))
    assert fused.shape == (2, 3) and torch.allclose(fused.sum(1), torch.ones(2))


def test_full_multiplier_resnet50_shapes():
    net = SpatioTemporalMultiplier().eval()
    with torch.no_grad():
        a, m = net(torch.randn(1, 2, 3, 112, 112), torch.randn(1, 2, 20, 112, 112))
    assert a.shape == (1, 3) and m.shape == (1, 3)
    assert list(net.appearance.state_dict()) == torchvision_resnet50_keys()


def _small(**kw) -> SpatioTemporalMultiplier:
    torch.manual_seed(0)
    return SpatioTemporalMultiplier(layers=(2, 2, 2, 2), width=8, flow_channels=4, dropout=0.0, **kw)


def test_identity_temporal_conv_leaves_outputs_unchanged_at_start():
    x = torch.randn(6, 5, 7, 7)
    assert torch.equal(TemporalConv(5)(x, frames=3), x)
    with_t, without = _small().eval(), _small(temporal_conv=False).eval()
    without.load_state_dict(with_t.state_dict(), strict=False)
    rgb, flow = torch.randn(2, 3, 3, 32, 32), torch.randn(2, 3, 4, 32, 32)
    for a, b in zip(with_t(rgb, flow), without(rgb, flow), strict=True):
        assert torch.allclose(a, b, atol=1e-6)
    # Once trained away from identity, the conv mixes neighbouring frames.
    with torch.no_grad():
        with_t.appearance_temporal[1].conv.weight[:, :, 0] += 0.5
    assert not torch.allclose(with_t(rgb, flow)[0], without(rgb, flow)[0], atol=1e-4)


def test_temporal_max_pooling_ignores_frame_order_at_init():
    net = _small().eval()
    rgb, flow = torch.randn(1, 4, 3, 32, 32), torch.randn(1, 4, 4, 32, 32)
    perm = torch.tensor([2, 0, 3, 1])
    a, m = net(rgb, flow)
    a2, m2 = net(rgb[:, perm], flow[:, perm])
    assert torch.allclose(a, a2, atol=1e-5) and torch.allclose(m, m2, atol=1e-5)


def test_gate_multiplies_the_residual_branch_only():
    torch.manual_seed(0)
    blk = Bottleneck(32, 8).eval()
    x, g = torch.randn(2, 32, 5, 5), torch.rand(2, 32, 5, 5)
    residual = blk.bn3(blk.conv3(blk.relu(blk.bn2(blk.conv2(blk.relu(blk.bn1(blk.conv1(x * g))))))))
    assert torch.allclose(blk(x, gate=g), torch.relu(residual + x), atol=1e-6)  # shortcut ungated
    assert torch.allclose(blk(x, gate=torch.ones_like(x)), blk(x))


def test_gating_sends_the_appearance_gradient_into_the_motion_stream():
    for gating in (True, False):
        net = _small(gating=gating)
        a, _ = net(torch.randn(2, 2, 3, 32, 32), torch.randn(2, 2, 4, 32, 32))
        a.sum().backward()
        grad = net.motion.conv1.weight.grad
        reached = grad is not None and grad.abs().sum() > 0
        assert reached == gating
        # Unit b of every stage is gated (one connection per stage): motion units after the
        # last gate get no appearance gradient.
        last = net.motion.layer4[1].conv3.weight.grad
        assert last is None or last.abs().sum() == 0


def test_multiplier_needs_a_unit_b_per_stage():
    with pytest.raises(ValueError, match="more than 1 units"):
        SpatioTemporalMultiplier(layers=(1, 1, 1, 1), width=8)
    assert ResNet((1, 1, 1, 1), width=8)(torch.zeros(1, 3, 112, 112)).shape == (1, 3)


def test_pretrained_files_reach_the_multiplier_streams(tmp_path):
    from lcprep.errors import ConfigError
    from lctrain.models.bundle import ModelConfig, PretrainedSpec, build_parts, load_weights

    torch.manual_seed(1)
    rgb_file = tmp_path / "r.pth"
    imagenet = ResNet((2, 2, 2, 2), width=8, num_classes=1000).state_dict()
    torch.save({"state_dict": imagenet}, rgb_file)
    parts = build_parts(ModelConfig("multiplier", width=0.125, resnet_layers=(2, 2, 2, 2)))
    notes = load_weights(parts, PretrainedSpec(rgb=str(rgb_file), flow_from_rgb=True))
    net = parts["multiplier"]
    assert torch.equal(net.appearance.layer2[1].conv2.weight, imagenet["layer2.1.conv2.weight"])
    assert torch.equal(net.motion.conv1.weight, cross_modality_conv1(imagenet["conv1.weight"], 20))
    assert any("cross-modality" in n for n in notes)
    with pytest.raises(ConfigError, match="use --model multiplier"):
        load_weights(build_parts(ModelConfig("disjoint", width=0.125)), PretrainedSpec(rgb=str(rgb_file)))
    (tmp_path / "junk.pth").write_bytes(b"not a torch file")
    with pytest.raises(ConfigError, match="cannot load"):
        load_weights(parts, PretrainedSpec(rgb=str(tmp_path / "junk.pth")))


@pytest.mark.parametrize("horizon", [20, 30, 40])
def test_every_model_runs_on_its_inputs_at_each_paper_horizon(horizon):
    import numpy as np
    from lctrain_fixtures import pattern

    from lcprep.format.sample import Sample
    from lctrain.data.transforms import InputSpec, ModelInputs
    from lctrain.models.bundle import ModelConfig, build_parts, fused_probs, part_logits

    rgb, flow = pattern(2, 40, 112, np.random.default_rng(0))
    sample = Sample("k", rgb, flow, 2, {})
    for model in ("disjoint", "multiplier", "spatial", "temporal"):
        item = ModelInputs(InputSpec(model, horizon=horizon, frames=2))(sample, np.random.default_rng(0))
        batch = {k: v.unsqueeze(0) for k, v in item.items() if isinstance(v, torch.Tensor)}
        parts = build_parts(ModelConfig(model, width=0.125, resnet_layers=(2, 2, 2, 2)))
        with torch.no_grad():
            logits = [x for n, m in parts.items() for x in part_logits(n, m.eval(), batch)]
        assert all(x.shape == (1, 3) for x in logits)
        assert fused_probs(logits).sum().item() == pytest.approx(1.0, abs=1e-5)


# -- the published gate, against a hand-built reference ---------------------------------------------


def _bn(x: torch.Tensor, bn: torch.nn.BatchNorm2d) -> torch.Tensor:
    return (x - bn.running_mean[None, :, None, None]) / torch.sqrt(bn.running_var[None, :, None, None] + bn.eps) \
        * bn.weight[None, :, None, None] + bn.bias[None, :, None, None]


def _unit_sum(blk: Bottleneck, shortcut_in: torch.Tensor, branch_in: torch.Tensor, tconv, frames: int) -> torch.Tensor:
    """One bottleneck written out with functional ops: shortcut(shortcut_in) + F(branch_in), pre-ReLU."""
    import torch.nn.functional as F

    out = torch.relu(_bn(F.conv2d(branch_in, blk.conv1.weight), blk.bn1))
    out = torch.relu(_bn(F.conv2d(out, blk.conv2.weight, stride=blk.conv2.stride, padding=1), blk.bn2))
    if tconv is not None:  # (B*T, C, H, W) -> (B, C, T, H, W), 3x1x1 conv over T, back
        bt, c, h, w = out.shape
        y = out.reshape(bt // frames, frames, c, h, w).permute(0, 2, 1, 3, 4)
        y = F.conv3d(y, tconv.conv.weight, padding=(1, 0, 0))
        out = y.permute(0, 2, 1, 3, 4).reshape(bt, c, h, w)
    out = _bn(F.conv2d(out, blk.conv3.weight), blk.bn3)
    sc = shortcut_in
    if blk.downsample is not None:
        sc = _bn(F.conv2d(shortcut_in, blk.downsample[0].weight, stride=blk.downsample[0].stride), blk.downsample[1])
    return out + sc


def _reference(net: SpatioTemporalMultiplier, rgb, flow, post_relu_gate: bool = False, pool: str = "time-first"):
    """The seed paper's Eq. 1 on two-unit stages (unit a, unit b), written out by hand:
    a_sum = shortcut(x) + F_a(x);  x_b = relu(a_sum);  m_b = relu(motion unit a)
    out  = relu(x_b + F_b(a_sum * m_b))   (the shortcut of b carries the ungated x_b)."""
    b, t = rgb.shape[:2]
    A, M = net.appearance, net.motion
    xa = torch.nn.functional.max_pool2d(
        torch.relu(_bn(torch.nn.functional.conv2d(rgb.flatten(0, 1), A.conv1.weight, stride=2, padding=3), A.bn1)),
        3, 2, 1)
    xm = torch.nn.functional.max_pool2d(
        torch.relu(_bn(torch.nn.functional.conv2d(flow.flatten(0, 1), M.conv1.weight, stride=2, padding=3), M.bn1)),
        3, 2, 1)
    for s in range(4):
        (a0, a1), (m0, m1) = A.stages[s], M.stages[s]
        ta, tm = net.appearance_temporal[s], net.motion_temporal[s]
        a_sum = _unit_sum(a0, xa, xa, None, t)
        m_b = torch.relu(_unit_sum(m0, xm, xm, None, t))
        x_b = torch.relu(a_sum)
        gate_in = (x_b if post_relu_gate else a_sum) * m_b
        xa = torch.relu(_unit_sum(a1, x_b, gate_in, ta, t))
        xm = torch.relu(_unit_sum(m1, m_b, m_b, tm, t))

    def head(net_, x):
        x = x.reshape(b, t, *x.shape[1:])
        pooled = x.amax(dim=1).mean(dim=(2, 3)) if pool == "time-first" else x.mean(dim=(3, 4)).amax(dim=1)
        return pooled @ net_.fc.weight.T + net_.fc.bias

    return head(A, xa), head(M, xm)


def _randomised(net: SpatioTemporalMultiplier) -> SpatioTemporalMultiplier:
    """BN statistics and temporal convs away from their identity-like init, so every term counts."""
    g = torch.Generator().manual_seed(3)
    with torch.no_grad():
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.copy_(torch.randn(m.num_features, generator=g) * 0.3)
                m.running_var.copy_(torch.rand(m.num_features, generator=g) + 0.5)
                m.weight.copy_(torch.rand(m.num_features, generator=g) + 0.5)
                m.bias.copy_(torch.randn(m.num_features, generator=g) * 0.3)
        for tc in [*net.appearance_temporal, *net.motion_temporal]:
            tc.conv.weight.add_(torch.randn(tc.conv.weight.shape, generator=g) * 0.05)
    return net.eval()


@pytest.mark.parametrize("pool", ["time-first", "space-first"])
def test_multiplier_matches_the_hand_built_two_unit_reference(pool):
    net = _randomised(_small(pool=pool))
    rgb, flow = torch.randn(2, 3, 3, 32, 32), torch.randn(2, 3, 4, 32, 32)
    with torch.no_grad():
        got = net(rgb, flow)
        want = _reference(net, rgb, flow, pool=pool)
        wrong = _reference(net, rgb, flow, post_relu_gate=True, pool=pool)  # the former post-ReLU gate
    for g_, w_ in zip(got, want, strict=True):
        assert torch.allclose(g_, w_, atol=1e-4, rtol=1e-4)
    # The reference tells the published gate from the post-ReLU one (so this test can fail).
    assert not torch.allclose(got[0], wrong[0], atol=1e-3)
    assert torch.allclose(got[1], wrong[1], atol=1e-4)  # the motion stream is not gated


def test_pool_order_is_max_over_time_first_by_default():
    net = _small().eval()
    assert net.pool == "time-first"
    x = torch.randn(2 * 3, 256, 4, 4)
    t_first = net._head(net.appearance, torch.relu(x), 2, 3)
    s_first = _small(pool="space-first").eval()._head(net.appearance, torch.relu(x), 2, 3)
    feats = torch.relu(x).reshape(2, 3, 256, 4, 4)
    assert torch.allclose(t_first, net.appearance.fc(feats.amax(1).mean((2, 3))), atol=1e-6)
    assert torch.allclose(s_first, net.appearance.fc(feats.mean((3, 4)).amax(1)), atol=1e-6)
    assert not torch.allclose(t_first, s_first, atol=1e-4)
    with pytest.raises(ValueError, match="pool"):
        _small(pool="avg")


def test_multiplier_loss_weights_and_dropout_default():
    import torch.nn.functional as F

    from lctrain.models.bundle import DEFAULT_DROPOUT, part_loss

    a, m = torch.randn(4, 3), torch.randn(4, 3)
    y = torch.tensor([0, 1, 2, 1])
    equal = part_loss("multiplier", [a, m], y, None)
    assert torch.allclose(equal, F.cross_entropy(a, y) + F.cross_entropy(m, y))  # official: equal weights
    assert torch.allclose(part_loss("multiplier", [a, m], y, None, 0.75),
                          0.75 * F.cross_entropy(a, y) + F.cross_entropy(m, y))
    assert DEFAULT_DROPOUT["multiplier"] == 0.8 and SpatioTemporalMultiplier().appearance.dropout.p == 0.8


# -- CNN-M: LRN constants and initialisation ------------------------------------------------------


def test_cnn_m_lrn_uses_krizhevskys_effective_constants():
    net = cnn_m_2048(3, width=0.25)
    lrn = [m for m in net.features if isinstance(m, torch.nn.LocalResponseNorm)]
    assert len(lrn) == 2
    torch.manual_seed(0)
    a = torch.rand(1, 24, 3, 3) * 200  # large activations, where alpha matters
    sq = torch.nn.functional.pad(a**2, (0, 0, 0, 0, 2, 2))
    window = torch.stack([sq[:, c : c + 5].sum(1) for c in range(24)], 1)  # channels c-2..c+2
    want = a / (2.0 + 1e-4 * window) ** 0.75  # Krizhevsky et al. 2012, section 3.3
    assert torch.allclose(lrn[0](a), want, rtol=1e-5)
    weak = a / (2.0 + 1e-4 / 5 * window) ** 0.75  # PyTorch's alpha=1e-4: 5x weaker
    assert not torch.allclose(lrn[0](a), weak, rtol=1e-2)


def test_cnn_m_kaiming_init_keeps_the_signal_through_depth():
    torch.manual_seed(0)
    x = torch.randn(8, 3, 112, 112)
    scales = {}
    for init in ("kaiming", "pytorch"):
        net = cnn_m_2048(3, width=0.25, init=init, dropout=0.0)
        h = net.features(x)
        scales[init] = h.pow(2).mean().sqrt().item()
    assert 0.3 < scales["kaiming"] < 10  # He-normal: RMS of pool5 features near the input's
    assert scales["pytorch"] < 0.1  # PyTorch's default shrinks it ~2.4x per layer
    net = cnn_m_2048(20, width=0.25)
    convs = [m for m in net.modules() if isinstance(m, (torch.nn.Conv2d, torch.nn.Linear))]
    for m in convs[:-1]:
        fan_in = m.weight[0].numel()
        assert m.weight.std().item() == pytest.approx((2 / fan_in) ** 0.5, rel=0.15)
        assert torch.count_nonzero(m.bias) == 0
    assert convs[-1].weight.std().item() == pytest.approx(0.01, rel=0.2)
    with pytest.raises(ValueError, match="init"):
        cnn_m_2048(3, init="xavier")


def test_cnn_m_default_init_fits_where_pytorchs_stalls():
    """Full-batch SGD on 12 fixed random images with random labels: the net has to memorise."""
    g = torch.Generator().manual_seed(0)
    x, y = torch.randn(12, 3, 48, 48, generator=g), torch.randint(0, 3, (12,), generator=g)
    final = {}
    for init in ("kaiming", "pytorch"):
        torch.manual_seed(0)
        net = cnn_m_2048(3, width=0.125, init=init, dropout=0.0, input_size=48)
        opt = torch.optim.SGD(net.parameters(), lr=1e-2, momentum=0.9)
        for _ in range(28):
            loss = torch.nn.functional.cross_entropy(net(x), y)
            opt.zero_grad()
            loss.backward()
            opt.step()
        final[init] = loss.item()
    assert final["kaiming"] < 0.5  # about 0.1 (measured)
    assert final["pytorch"] > 1.0  # stays near ln 3 = 1.099 (1.08 measured)


def _drifting_windows(n: int = 48, horizon: int = 20) -> tuple[torch.Tensor, torch.Tensor]:
    """Box trajectories as lctrain.data.transforms.box_trajectory gives them, at the scale measured on
    synthetic drives at TTE 20: the first box 0.1 box widths right of the last one for LLC (left
    for RLC, none for NLC), noise of 0.05 widths and size ratios of 1 +- 0.08, all fading to the
    last box."""
    g = torch.Generator().manual_seed(0)
    y = torch.arange(n) % 3
    fade = torch.linspace(1, 0, horizon)
    x = torch.zeros(n, horizon, 4)
    x[..., 0] = torch.tensor([0.0, 0.1, -0.1])[y][:, None] * fade + 0.05 * torch.randn(n, horizon, generator=g) * fade
    x[..., 1] = 0.05 * torch.randn(n, horizon, generator=g) * fade
    x[..., 2] = 1 + 0.08 * torch.randn(n, horizon, generator=g) * fade
    x[..., 3] = 1 + 0.07 * torch.randn(n, horizon, generator=g) * fade
    return x, y


def test_trajectory_input_is_brought_to_unit_order():
    from lctrain.models.trajectory import INPUT_SCALE, normalise_trajectory

    x, _ = _drifting_windows()
    z = normalise_trajectory(x)
    assert torch.equal(z[:, -1], torch.zeros_like(z[:, -1]))  # the last box: offsets 0, log size ratios 0
    assert torch.allclose(z[..., 2], torch.log(x[..., 2]) * INPUT_SCALE)
    assert 0.3 < float(z.std()) < 3  # raw, the spread is ~0.07 beside the size ratios' constant 1


def test_trajectory_net_fits_small_drifts_that_raw_features_do_not():
    """60 full-batch AdamW steps at lr 1e-3 (the default): measured loss 0.34 and every window
    right with the normalised input, 1.03 and 77 % on the raw features."""
    from lctrain.models import TrajectoryNet

    x, y = _drifting_windows()
    final = {}
    for raw in (False, True):
        torch.manual_seed(0)
        net = TrajectoryNet(20, width=0.25, dropout=0.0)
        f = net.net if raw else net
        opt = torch.optim.AdamW(net.parameters(), lr=1e-3, weight_decay=5e-4)
        for _ in range(60):
            loss = torch.nn.functional.cross_entropy(f(x), y)
            opt.zero_grad()
            loss.backward()
            opt.step()
        final[raw] = (loss.item(), float((f(x).argmax(1) == y).float().mean()))
    assert final[False][0] < 0.6 and final[False][1] == 1.0
    assert final[True][0] > 0.9
