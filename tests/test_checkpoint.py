"""Self-describing agent checkpoints: a trained agent runs through make_agent / lingonav evaluate."""

from __future__ import annotations

import json

import pytest

torch = pytest.importorskip("torch")

from lingonav.agents.baselines import make_agent  # noqa: E402
from lingonav.agents.checkpoint import dataclass_from_dict, load_agent, read_checkpoint  # noqa: E402
from lingonav.agents.pointnav_models import BCPolicy, BCPolicyConfig, PolicyInputConfig  # noqa: E402
from lingonav.errors import FormatError, OptionError  # noqa: E402
from lingonav.training.bc import save_checkpoint  # noqa: E402


def _policy() -> BCPolicy:
    torch.manual_seed(0)
    return BCPolicy(BCPolicyConfig(inputs=PolicyInputConfig(sensors=("depth",), resolution=16)))


def test_round_trip_and_required_sensors(tmp_path) -> None:
    p = tmp_path / "bc.pt"
    policy = _policy()
    save_checkpoint(p, policy, {"name": "bc-test"})
    ck = read_checkpoint(p)
    assert ck["kind"] == "bc" and ck["task"] == "pointnav" and ck["visual"] == {"sensors": ["depth"], "width": 16, "height": 16}
    loaded = load_agent(p)
    assert dataclass_from_dict(BCPolicyConfig, ck["config"]) == policy.config
    for a, b in zip(loaded.agent.policy.state_dict().values(), policy.state_dict().values()):
        assert torch.equal(a, b)
    agent = make_agent(str(p))
    assert agent.required_visual["sensors"] == ["depth"] and agent.trained_task == "pointnav"


def test_bad_checkpoints_are_format_errors(tmp_path) -> None:
    with pytest.raises(FormatError, match="not found"):
        read_checkpoint(tmp_path / "missing.pt")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(FormatError, match="not a PyTorch checkpoint"):
        read_checkpoint(junk)
    other = tmp_path / "other.pt"
    torch.save({"state_dict": {}}, other)
    with pytest.raises(FormatError, match="format"):
        read_checkpoint(other)


def test_lingonav_evaluate_runs_a_checkpoint(tmp_path) -> None:
    from lingonav.cli import main
    from lingonav.evaluation.runner import evaluate
    from lingonav.world.house import generate_house
    from lingonav.tasks.registry import get_task

    p = tmp_path / "bc.pt"
    save_checkpoint(p, _policy())
    data = tmp_path / "data"
    assert main(["dataset", "generate", "--task", "pointnav", "--houses", "3", "--episodes", "2", "--rooms", "4-5",
                 "--out", str(data)]) == 0  # fmt: skip
    out = tmp_path / "run"
    assert main(["evaluate", "--data", str(data), "--task", "pointnav", "--agent", str(p), "--split", "val_unseen",
                 "--out", str(out)]) == 0  # fmt: skip
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["summary"]["success"]["n"] >= 1
    # A checkpoint trained on another task is refused.
    scene = generate_house(1, rooms=(4, 5))
    eps = get_task("roomnav").sample(scene, 1, seed=0, split="val_unseen")
    with pytest.raises(OptionError, match="trained on 'pointnav'"):
        evaluate(make_agent(str(p)), "roomnav", eps, {scene.id: scene})
