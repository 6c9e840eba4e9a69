"""The runnable examples in examples/ run (so they do not rot)."""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _run(name: str, argv: list[str], monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sys, "argv", [name, *argv])
    runpy.run_path(str(EXAMPLES / name), run_name="__main__")


def test_export_to_duet(tmp_path, monkeypatch, capsys) -> None:
    _run("export_to_duet.py", ["--houses", "2", "--out", str(tmp_path / "export")], monkeypatch)
    out = capsys.readouterr().out
    assert "BBoxes.json key" in out and "val_unseen ['R2R_val_unseen.json'" in out


@pytest.mark.slow  # the checkpoint path itself is in tests/test_checkpoint.py; this runs the script end to end
def test_evaluate_checkpoint(tmp_path, monkeypatch, capsys) -> None:
    torch = pytest.importorskip("torch")
    from lingonav.agents.pointnav_models import BCPolicy, BCPolicyConfig, PolicyInputConfig
    from lingonav.cli import main
    from lingonav.training.bc import save_checkpoint

    torch.manual_seed(0)
    ck = tmp_path / "bc.pt"
    save_checkpoint(ck, BCPolicy(BCPolicyConfig(inputs=PolicyInputConfig(sensors=("depth",), resolution=16))))
    data = tmp_path / "data"
    assert main(["dataset", "generate", "--task", "pointnav", "--houses", "3", "--episodes", "2", "--rooms", "4-5",
                 "--out", str(data)]) == 0  # fmt: skip
    capsys.readouterr()
    _run("evaluate_checkpoint.py", [str(data), str(ck), "--limit", "2"], monkeypatch)
    out = capsys.readouterr().out
    assert "bc" in out and "random" in out


def test_checkpoint_in_gym(tmp_path, monkeypatch, capsys) -> None:
    torch = pytest.importorskip("torch")
    from lingonav.agents.roomnav_models import RoomNavModelConfig, RoomNavNavigator
    from lingonav.agents.visual_encoder import (
        FrozenVisualEncoder,
        PanoramaFeaturizer,
        RoomObjectCNN,
        VisualEncoderConfig,
    )
    from lingonav.tasks.roomnav import RoomNavConfig
    from lingonav.training.roomnav_trainer import save_roomnav_checkpoint

    torch.manual_seed(0)  # an untrained tiny RoomNav navigator: what matters here is that the script runs it
    enc = VisualEncoderConfig(channels=(4,), feature_dim=8)
    featurizer = PanoramaFeaturizer(FrozenVisualEncoder(RoomObjectCNN(enc)), enc)
    model = RoomNavNavigator(RoomNavModelConfig(feature_dim=featurizer.dim, hidden=8, visual_dim=8))
    ck = save_roomnav_checkpoint(tmp_path / "rn.pt", model, featurizer, task_config=RoomNavConfig(max_steps=10))
    _run("checkpoint_in_gym.py", [str(ck), "--episodes", "2", "--houses", "1", "--episodes-per-house", "2"], monkeypatch)
    out = capsys.readouterr().out
    assert "in lingonav/RoomNav-v0: observes panorama_rgb, target_room" in out and "mean over 2 episodes" in out
