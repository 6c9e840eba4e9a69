"""RoomNav navigator, modules and the shared visual encoder: shapes, losses, CS_RS adjacency."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from lingonav.agents.roomnav_models import (
    DETECTION_POSITIONS,
    END_TOKEN,
    IGNORE,
    MODULES,
    NUM_ACTIONS,
    NUM_ROOM_TYPES,
    RoomNavModelConfig,
    RoomNavNavigator,
    RoomSequenceModel,
    modules_label,
    parse_modules,
    sequence_loss,
)
from lingonav.agents.visual_encoder import (
    NO_ROOM,
    FrozenVisualEncoder,
    PanoramaFeaturizer,
    RoomObjectCNN,
    VisualEncoderConfig,
    render_config,
    view_room_types,
)
from lingonav.errors import OptionError
from lingonav.training.roomnav_trainer import Labels, LossWeights, Sample, collate, roomnav_losses
from lingonav.world.house import generate_house
from lingonav.world.vocab import ROOM_TYPE_INDEX

ALL = "+".join(MODULES)


def test_parse_modules_and_labels() -> None:
    assert parse_modules("baseline") == ()
    assert parse_modules("SU_PN+CS_Nxt") == ("cs_nxt", "su_pn")
    assert modules_label(("su_pn", "cs_nxt")) == "CS_Nxt+SU_PN"
    assert modules_label(()) == "baseline"
    with pytest.raises(OptionError, match="CS_Foo"):
        parse_modules("CS_Foo")


def _tiny_samples(n: int = 3, t_max: int = 6, d: int = 8, seed: int = 0) -> list[Sample]:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        t = t_max - i
        labels = Labels(
            actions=np.r_[rng.integers(1, 4, t - 1), 0],
            next_room=rng.integers(0, NUM_ROOM_TYPES, t),
            detection=rng.integers(-1, NUM_ROOM_TYPES, (t, 4)),
            current_room=rng.integers(0, NUM_ROOM_TYPES, t),
            sequence=np.array([3, 7, END_TOKEN, IGNORE]),
            questions=np.array([1, 2]),
            answers=np.array([1.0, 0.0], dtype=np.float32),
            target=int(rng.integers(NUM_ROOM_TYPES)),
        )
        out.append(Sample(rng.normal(size=(t, 3, d)).astype(np.float32), labels))
    return out


@pytest.mark.parametrize("mods", ["baseline", "cs_nxt", "cs_rs", "cs_nxt+cs_rs", "su_rd", "su_cr", "su_pn", ALL])
def test_navigator_shapes_and_losses(mods: str) -> None:
    torch.manual_seed(0)
    cfg = RoomNavModelConfig(modules=parse_modules(mods), feature_dim=8, hidden=16, visual_dim=16, room_embed=8)
    model = RoomNavNavigator(cfg)
    batch = collate(_tiny_samples(d=8))
    b, t = batch["prev_actions"].shape
    out = model(batch["features"], batch["prev_actions"], batch["targets"], batch["lengths"], sequence_teacher=batch["sequence"])
    assert out.action_logits.shape == (b, t, NUM_ACTIONS)
    assert out.value.shape == (b, t)
    assert out.hidden.shape == (b, t, 16)
    assert (out.next_room_logits is not None) == cfg.has("cs_nxt")
    assert (out.sequence_logits is not None) == cfg.has("cs_rs")
    assert (out.detection_logits is not None) == cfg.has("su_rd")
    assert (out.current_room_logits is not None) == cfg.has("su_cr")
    if cfg.has("cs_nxt"):
        assert out.next_room_logits.shape == (b, t, NUM_ROOM_TYPES)
    if cfg.has("cs_rs"):
        assert out.sequence_logits.shape == (b, cfg.sequence_length, NUM_ROOM_TYPES + 1)
    if cfg.has("su_rd"):
        assert out.detection_logits.shape == (b, t, len(DETECTION_POSITIONS), NUM_ROOM_TYPES)
    if cfg.has("su_pn"):
        assert model.answer(out.hidden[:, -1], batch["questions"]).shape == (b, 2)
    losses = roomnav_losses(model, batch, LossWeights())
    assert set(losses) == {"action", "total", *cfg.modules}
    for v in losses.values():
        assert torch.isfinite(v) and v.item() > 0
    w = LossWeights()
    expected = sum(getattr(w, k) * v for k, v in losses.items() if k != "total")
    assert losses["total"].item() == pytest.approx(float(expected.detach()), rel=1e-5)
    losses["total"].backward()
    assert model.actor.weight.grad is not None and model.actor.weight.grad.abs().sum() > 0


def test_padding_does_not_change_outputs() -> None:
    """A short episode gives the same outputs alone and padded in a batch with a longer one."""
    torch.manual_seed(0)
    model = RoomNavNavigator(RoomNavModelConfig(modules=parse_modules(ALL), feature_dim=8, hidden=16, visual_dim=16, room_embed=8)).eval()
    samples = _tiny_samples(d=8)
    both = collate(samples)
    alone = collate(samples[2:])
    n = int(alone["lengths"][0])
    with torch.no_grad():
        a = model(both["features"], both["prev_actions"], both["targets"], both["lengths"]).action_logits[2, :n]
        b = model(alone["features"], alone["prev_actions"], alone["targets"], alone["lengths"]).action_logits[0]
    torch.testing.assert_close(a, b)


def test_step_matches_sequence() -> None:
    """Running step() T times reproduces forward() on the same episode."""
    torch.manual_seed(1)
    model = RoomNavNavigator(RoomNavModelConfig(modules=parse_modules(ALL), feature_dim=8, hidden=16, visual_dim=16, room_embed=8)).eval()
    batch = collate(_tiny_samples(n=1, d=8))
    with torch.no_grad():
        seq = model(batch["features"], batch["prev_actions"], batch["targets"], batch["lengths"])
        state = model.initial_state(1)
        for t in range(int(batch["lengths"][0])):
            o, state = model.step(batch["features"][:, t], batch["prev_actions"][:, t], batch["targets"], state)
            torch.testing.assert_close(o.action_logits, seq.action_logits[:, t])
            torch.testing.assert_close(o.next_room_logits, seq.next_room_logits[:, t])


def test_room_sequence_model_reproduces_trained_adjacency() -> None:
    """CS_RS trained on routes of hand-built houses generates those routes from the target alone.

    Hand-built houses: a bathroom is reached through a bedroom from the hallway; the kitchen
    from the dining room from the living room; the garage through the laundry room from the
    hallway; the office straight from the hallway.
    """
    t = ROOM_TYPE_INDEX
    routes = {
        "bathroom": ["bedroom", "hallway"],
        "kitchen": ["dining room", "living room"],
        "garage": ["laundry room", "hallway"],
        "office": ["hallway"],
    }
    length = 4
    targets, seqs = [], []
    for target, before in routes.items():
        s = [t[r] for r in before] + [END_TOKEN]
        targets.append(t[target])
        seqs.append(s + [IGNORE] * (length - len(s)))
    target = torch.tensor(targets * 8)
    teacher = torch.tensor(seqs * 8)
    torch.manual_seed(0)
    model = RoomSequenceModel(torch.nn.Embedding(NUM_ROOM_TYPES, 16), hidden=32, length=length)
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    for _ in range(150):
        loss = sequence_loss(model(target, teacher)[0], teacher)
        opt.zero_grad()
        loss.backward()
        opt.step()
    gen = model.generate(torch.tensor(targets))
    for row, s in zip(gen.tolist(), seqs):
        n = s.index(END_TOKEN) + 1
        assert row[:n] == s[:n]


def test_view_room_types_mode_of_eye_level_band() -> None:
    sem = np.full((2, 8, 4), -1, dtype=np.int16)
    sem[0, 2:6, :3] = 5  # eye-level band mostly room 5
    sem[0, 2:6, 3] = 2
    sem[0, :2] = 9  # ceiling rows are ignored
    assert view_room_types(sem).tolist() == [5, NO_ROOM]


def test_encoder_and_featurizer_cache() -> None:
    torch.manual_seed(0)
    cfg = VisualEncoderConfig(resolution=16, channels=(8, 16), feature_dim=12)
    enc = FrozenVisualEncoder(RoomObjectCNN(cfg))
    scene = generate_house(3, rooms=(5, 6))
    f = PanoramaFeaturizer(enc, cfg)
    cam = f.sensor()
    assert (cam.views, cam.width, cam.height, cam.hfov_deg, cam.camera_height, cam.depth) == (3, 16, 16, cfg.hfov_deg, cfg.camera_height, False)
    cells = np.argwhere((scene.occupancy == 0) & (scene.room_ids >= 0))[::200][:4]
    pos = np.stack(scene.cell_to_world(cells[:, 0], cells[:, 1]), axis=1)
    hd = np.deg2rad([0.0, 90.0, 180.0, 270.0])
    o = f.observe(scene, pos, hd)
    assert o.features.shape == (4, 3, 12) and o.view_rooms.shape == (4, 3) and o.current_room.shape == (4,)
    # Features are the encoder's output on the sensor's images, nothing else.
    images = f.render_sensor(scene, pos, hd)["panorama_rgb"]
    np.testing.assert_allclose(o.features, enc.encode(images), rtol=1e-5, atol=1e-6)
    assert f.misses == 12 and f.hits == 0 and len(f) == 12
    # The same images again: cache hits, same features; a moved pose is a new image.
    np.testing.assert_array_equal(f.features(images), o.features)
    assert f.hits == 12
    moved = f.features(f.render_sensor(scene, pos + 0.05, hd)["panorama_rgb"])
    assert f.misses == 24 and not np.allclose(moved, o.features)
    fresh = PanoramaFeaturizer(enc, cfg, cache=False).features(images)
    np.testing.assert_allclose(fresh, o.features, rtol=1e-5, atol=1e-6)
    small = PanoramaFeaturizer(enc, cfg, max_cache=5)
    small.features(images)
    assert len(small) == 5
    np.testing.assert_allclose(small.features(images), o.features, rtol=1e-5, atol=1e-6)
    assert all(p.requires_grad is False for p in enc.module.parameters())


def test_featurizer_depth_profile_features() -> None:
    from lingonav.agents.visual_encoder import depth_profile
    from lingonav.sim.render import Renderer

    torch.manual_seed(0)
    cfg = VisualEncoderConfig(resolution=16, channels=(8, 16), feature_dim=12)
    enc = FrozenVisualEncoder(RoomObjectCNN(cfg))
    scene = generate_house(3, rooms=(5, 6))
    cells = np.argwhere((scene.occupancy == 0) & (scene.room_ids >= 0))[::200][:3]
    pos = np.stack(scene.cell_to_world(cells[:, 0], cells[:, 1]), axis=1)
    hd = np.deg2rad([0.0, 90.0, 180.0])
    plain = PanoramaFeaturizer(enc, cfg).observe(scene, pos, hd)
    f = PanoramaFeaturizer(enc, cfg, depth_bins=4)
    assert f.dim == 16 and f.sensor().depth
    o = f.observe(scene, pos, hd)
    assert o.features.shape == (3, 3, 16)
    np.testing.assert_allclose(o.features[..., :12], plain.features, rtol=1e-5, atol=1e-6)  # encoder part unchanged
    depth = Renderer(scene, render_config(cfg, ("depth",))).render_panorama(pos, hd, 3)["depth"]
    want = depth_profile(depth.reshape(-1, 16, 16), 4).reshape(3, 3, 4)
    np.testing.assert_allclose(o.features[..., 12:], want, rtol=1e-5, atol=1e-6)
    assert np.all(o.features[..., 12:] > 0)  # log(1 + depth) of a room interior
    with pytest.raises(OptionError, match="panorama_depth"):
        f.features(f.render_sensor(scene, pos, hd)["panorama_rgb"])  # depth features need the depth sensor
