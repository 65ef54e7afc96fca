"""Damaged checkpoints (docs/bad_input.md, "Checkpoints and policies"): every shipped checkpoint loads unchanged, and a
copy with 64 bytes XORed in the middle, a copy cut short, or a cut-short metadata JSON is
refused with an error naming the file and the command that retrains it (not a silent load,
a bare ``JSONDecodeError`` or ``OSError: [Errno 22]``)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import torch

from cotograsp_gym.file_integrity import DamagedFileError, sha256_of_file
from cotograsp_gym.hands import load_hand
from cotograsp_gym.planners.pipeline.checkpoint import load_checkpoint
from cotograsp_gym.planners.rl.planner import CHECKPOINTS as RL_CHECKPOINTS
from cotograsp_gym.planners.rl.planner import load_policy

PLANNERS = Path(load_checkpoint.__code__.co_filename).resolve().parents[1]
PIPELINE = sorted((PLANNERS / family / "checkpoints" / f"{hand}.pt")
                  for family in ("cotograsp", "goag") for hand in ("shadow", "allegro"))
POLICIES = sorted(RL_CHECKPOINTS.glob("*/policy.pt"))


def _id(path: Path) -> str:
    return f"{path.parent.parent.name}/{path.name}" if path.name != "policy.pt" else path.parent.name


def test_every_shipped_checkpoint_is_covered():
    assert len(PIPELINE) == 4 and all(p.is_file() for p in PIPELINE)
    assert len(POLICIES) == 6


def _xor_middle(path: Path, n_bytes: int = 64) -> None:
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    for i in range(middle, middle + n_bytes):
        data[i] ^= 0xA5
    path.write_bytes(bytes(data))


def _cut(path: Path, keep: float = 0.6) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


# ------------------------------------------------------------------ CoToGrasp and GOAG


@pytest.mark.parametrize("weights", PIPELINE, ids=_id)
def test_item4_a_shipped_pipeline_checkpoint_loads_its_recorded_weights(weights):
    model, metadata = load_checkpoint(weights)
    assert metadata["weights_sha256"] == sha256_of_file(weights)
    raw = torch.load(weights, map_location="cpu", weights_only=True)
    loaded = model.state_dict()
    assert set(loaded) == set(raw)
    assert all(torch.equal(loaded[name], raw[name]) for name in raw)


def _pipeline_copy(weights: Path, tmp_path: Path) -> Path:
    shutil.copy(weights, tmp_path / weights.name)
    shutil.copy(weights.with_suffix(".json"), tmp_path / weights.with_suffix(".json").name)
    return tmp_path / weights.name


@pytest.mark.parametrize("damage", [_xor_middle, _cut], ids=["xor-64-bytes", "cut-short"])
@pytest.mark.parametrize("weights", PIPELINE, ids=_id)
def test_item4_a_damaged_pipeline_checkpoint_is_refused(weights, tmp_path, damage):
    copy = _pipeline_copy(weights, tmp_path)
    damage(copy)
    family = weights.parent.parent.name
    with pytest.raises(DamagedFileError) as caught:
        load_checkpoint(copy, f"python -m cotograsp_gym.planners.{family}.train --hand {weights.stem} --seed 0")
    message = str(caught.value)
    assert str(copy) in message and "is damaged or was replaced" in message
    assert f"retrain with: python -m cotograsp_gym.planners.{family}.train --hand {weights.stem}" in message


@pytest.mark.parametrize("weights", PIPELINE[:1], ids=_id)
def test_item5_a_cut_short_checkpoint_json_names_the_file_and_line(weights, tmp_path):
    copy = _pipeline_copy(weights, tmp_path)
    meta = copy.with_suffix(".json")
    _cut(meta, 0.5)
    with pytest.raises(DamagedFileError) as caught:
        load_checkpoint(copy, "python -m cotograsp_gym.planners.cotograsp.train --hand allegro --seed 0")
    message = str(caught.value)
    assert message.startswith(f"{meta} is not valid JSON: ") and " at line " in message and "cut short" in message
    assert message.endswith("retrain with: python -m cotograsp_gym.planners.cotograsp.train --hand allegro --seed 0")


def test_item5_a_checkpoint_json_without_a_digest_is_refused(tmp_path):
    import json

    copy = _pipeline_copy(PIPELINE[0], tmp_path)
    meta = json.loads(copy.with_suffix(".json").read_text())
    del meta["weights_sha256"]
    copy.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(DamagedFileError, match=r"records no sha256 of allegro.pt"):
        load_checkpoint(copy)


def test_the_planners_say_how_to_retrain():
    from cotograsp_gym.planners.cotograsp.model import train_command

    assert train_command("shadow") == "python -m cotograsp_gym.planners.cotograsp.train --hand shadow --seed 0"


# ------------------------------------------------------------------ RL policies


@pytest.mark.parametrize("policy", POLICIES, ids=_id)
def test_item4_a_shipped_policy_loads_its_recorded_weights(policy):
    import json

    hand = load_hand(json.loads((policy.parent / "metadata.json").read_text())["hand"])
    loaded, metadata = load_policy(policy, hand)
    assert metadata["policy_sha256"] == sha256_of_file(policy)
    raw = torch.load(policy, map_location="cpu", weights_only=True)
    state = loaded.state_dict()
    assert all(torch.equal(state[name], raw[name]) for name in raw)


def _policy_copy(policy: Path, tmp_path: Path) -> Path:
    folder = tmp_path / policy.parent.name
    folder.mkdir()
    shutil.copy(policy, folder / "policy.pt")
    shutil.copy(policy.parent / "metadata.json", folder / "metadata.json")
    return folder / "policy.pt"


@pytest.mark.parametrize("damage", [_xor_middle, _cut], ids=["xor-64-bytes", "cut-short"])
@pytest.mark.parametrize("policy", POLICIES, ids=_id)
def test_item4_a_damaged_policy_is_refused(policy, tmp_path, damage):
    import json

    copy = _policy_copy(policy, tmp_path)
    damage(copy)
    metadata = json.loads((copy.parent / "metadata.json").read_text())
    with pytest.raises(DamagedFileError) as caught:
        load_policy(copy, load_hand(metadata["hand"]))
    message = str(caught.value)
    assert str(copy) in message and "is damaged or was replaced" in message
    assert f"retrain with: {metadata['command']}" in message


def test_item5_a_cut_short_policy_metadata_names_the_file(tmp_path):
    copy = _policy_copy(POLICIES[0], tmp_path)
    _cut(copy.parent / "metadata.json", 0.5)
    with pytest.raises(DamagedFileError) as caught:
        load_policy(copy, load_hand("allegro"))
    message = str(caught.value)
    assert message.startswith(f"{copy.parent / 'metadata.json'} is not valid JSON: ") and " at line " in message
    assert "retrain with: python -m cotograsp_gym.planners.rl.train --hand allegro" in message
