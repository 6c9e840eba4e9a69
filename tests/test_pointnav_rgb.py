"""The seed's RGB model: a frozen ResNet-18 (label-free pre-training or local weights), 2 FC + BN, the LSTM."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from lingonav.agents.pointnav_models import (
    BCPolicy,
    BCPolicyConfig,
    FrozenRGBEncoder,
    PolicyInputConfig,
    ResNet18,
    RGBPretrainConfig,
    pretrain_rgb_encoder,
)
from lingonav.tasks.batch import VisualConfig
from lingonav.tasks.loop import run_episodes
from lingonav.tasks.pointnav import (
    PointNavBatch,
    PointNavConfig,
    sample_pointnav_episodes,
)
from lingonav.training.bc import BCAgent, BCConfig, run_epoch, train_bc
from lingonav.training.demos import DemoConfig, collect_demonstrations, with_features
from lingonav.world.house import generate_house

#: torchvision.models.resnet18's parameter count (11,689,512) without its 1000-way classifier.
RESNET18_NO_FC = 11_689_512 - (512 * 1000 + 1000)


def test_resnet18_has_torchvisions_shape_and_names():
    m = ResNet18()
    assert sum(p.numel() for p in m.parameters()) == RESNET18_NO_FC
    keys = set(m.state_dict())
    for k in ("conv1.weight", "bn1.running_mean", "layer1.0.conv1.weight", "layer2.0.downsample.0.weight",
              "layer2.0.downsample.1.running_var", "layer4.1.bn2.bias"):  # fmt: skip
        assert k in keys, k
    assert m.eval()(torch.zeros(2, 3, 32, 32)).shape == (2, 512)


def test_local_weights_load_and_bad_files_are_named(tmp_path):
    torch.manual_seed(0)
    src = ResNet18().eval()
    state = {**src.state_dict(), "fc.weight": torch.zeros(1000, 512), "fc.bias": torch.zeros(1000)}
    path = tmp_path / "resnet18.pth"
    torch.save(state, path)
    dst = ResNet18()
    dst.load_weights(path)
    x = torch.randn(2, 3, 32, 32)
    torch.testing.assert_close(dst.eval()(x), src(x))
    bad = tmp_path / "bad.pth"
    torch.save({"conv1.weight": torch.zeros(64, 3, 7, 7)}, bad)
    with pytest.raises(ValueError, match="bad.pth"):
        ResNet18().load_weights(bad)


def test_pretraining_is_label_free_seeded_and_frozen():
    scene = generate_house(3, rooms=4)
    cfg = RGBPretrainConfig(views=24, resolution=16, steps=2, batch_size=8)
    enc1, hist = pretrain_rgb_encoder([scene], cfg)
    enc2, _ = pretrain_rgb_encoder([scene], cfg)
    assert hist and np.isfinite(hist[-1].loss) and 0.0 <= hist[-1].pair_accuracy <= 1.0
    assert not enc1.backbone.training and not any(p.requires_grad for p in enc1.backbone.parameters())
    imgs = np.random.default_rng(0).integers(0, 255, (3, 16, 16, 3), dtype=np.uint8)
    # seeded end to end (up to float reassociation: oneDNN's kernels depend on the thread pool)
    np.testing.assert_allclose(enc1.encode(imgs), enc2.encode(imgs), rtol=1e-3, atol=1e-3)
    enc3, _ = pretrain_rgb_encoder([scene], RGBPretrainConfig(views=24, resolution=16, steps=2, batch_size=8, seed=1))
    assert np.abs(enc3.encode(imgs) - enc1.encode(imgs)).max() > 1e-2
    np.testing.assert_array_equal(enc1.encode(imgs), enc1.encode(imgs))  # a function of the images


def test_bc_on_frozen_features_end_to_end(tmp_path):
    scene = generate_house(7, rooms=4)
    eps = sample_pointnav_episodes(scene, 4, seed=1)
    demos = collect_demonstrations(eps, {scene.id: scene}, tmp_path, DemoConfig(sensors=("rgb",), resolution=16, num_slots=4),
                                   show_progress=False)  # fmt: skip
    torch.manual_seed(0)
    encoder = FrozenRGBEncoder(ResNet18())
    feats = with_features(demos.trajectories, encoder.encode)
    assert [t.episode_id for t in feats] == [t.episode_id for t in demos.trajectories]
    assert feats[0].observations["rgb_features"].shape == (len(feats[0]), 512) and "rgb" not in feats[0].observations
    inputs = PolicyInputConfig(sensors=("rgb_features",), resolution=16)
    pcfg = BCPolicyConfig(inputs=inputs, fc_layers=2, embed=24, hidden=12)
    policy = BCPolicy(pcfg)
    assert sum(isinstance(m, torch.nn.BatchNorm1d) for m in policy.block) == 2  # 2 FC + ReLU + BN
    res = train_bc(feats, feats, BCConfig(policy=pcfg, epochs=1, batch_size=2), None, policy=policy)
    _, acc, n = run_epoch(res.policy, feats, 2)
    assert 0.0 <= acc <= 1.0 and n == sum(len(t) for t in feats)
    with pytest.raises(ValueError, match="encoder"):
        BCAgent(res.policy)
    batch = PointNavBatch({scene.id: scene}, 2, config=PointNavConfig(max_steps=30), visual=VisualConfig(sensors=("rgb",), width=16, height=16))
    out = [r for _, _, r in run_episodes(batch, BCAgent(res.policy, encoder=encoder), eps[:2])]
    assert len(out) == 2
