"""VLN-CE json.gz files: round trip, real R2R-CE records, vocabulary, malformed files."""

import gzip
import json

import pytest

from decovln.core.episode_io import read_episodes, read_ground_truth, write_split
from decovln.core.interfaces import DATASETS
from decovln.core.types import Episode, EpisodeError, Goal, Instruction
from decovln.pipeline.graph.episodes import build_vocab, tokenize_episodes

# A record shaped exactly like R2R_VLNCE_v1-3_preprocessed/val_unseen/val_unseen.json.gz
REAL_R2R_CE = {
    "episode_id": 1,
    "trajectory_id": 4,
    "scene_id": "mp3d/2azQ1b91cZZ/2azQ1b91cZZ.glb",
    "start_position": [-16.267200469970703, 0.1518409252166748, 0.7068600058555603],
    "start_rotation": [0, 0.9170600771903992, 0, -0.39874908328056335],
    "info": {"geodesic_distance": 6.426799774169922},
    "goals": [{"position": [-12.35669994354248, 0.1518409252166748, 4.923730850219727], "radius": 3.0}],
    "instruction": {
        "instruction_text": "Walk between the columns and make a sharp turn right. Walk down the steps and stop on the landing. ",
        "instruction_tokens": [2384, 313, 2202, 2297, 103, 1283, 15, 2119, 1961, 0, 0],
    },
    "reference_path": [
        [-16.267200469970703, 0.1518409252166748, 0.7068600058555603],
        [-14.546699523925781, 0.1518409252166748, 2.6366100311279297],
        [-12.35669994354248, 0.1518409252166748, 4.923730850219727],
    ],
}


def write_gz(path, obj):
    with gzip.open(path, "wt", encoding="utf-8") as f:
        json.dump(obj, f)


def episode(i: int, text: str = "Walk into the kitchen and stop by the red fridge.") -> Episode:
    return Episode(f"r2r_style/train/{i:06d}", i, "train_000", [1.0, 0.0, -2.0], [0.0, 0.0, 0.0, 1.0],
                   [Goal([4.0, 0.0, -6.0], 3.0)], [[1.0, 0.0, -2.0], [4.0, 0.0, -6.0]], Instruction(text),
                   {"geodesic_distance": 5.0})


def test_round_trip_with_vocab_and_ground_truth(tmp_path):
    episodes = [episode(0), episode(1, "Turn left, pass the sofa.")]
    vocab = build_vocab(e.instruction.instruction_text for e in episodes)
    tokenize_episodes(episodes, vocab)
    assert vocab["word_list"][:2] == ["<pad>", "<unk>"] and "fridge" in vocab["word2idx_dict"]
    assert episodes[1].instruction.instruction_tokens == [vocab["word2idx_dict"][w] for w in ("turn", "left", "pass", "the", "sofa")]
    gt = {e.episode_id: {"locations": [e.start_position, e.goal_position], "actions": [1, 0], "forward_steps": 1} for e in episodes}
    write_split(tmp_path, "train", episodes, vocab, gt)
    assert read_episodes(tmp_path / "train.json.gz") == episodes
    with gzip.open(tmp_path / "train.json.gz", "rt") as f:
        assert json.load(f)["instruction_vocab"] == vocab  # VLN-CE's field
    assert read_ground_truth(tmp_path / "train_gt.json.gz") == gt
    assert not list(tmp_path.glob(".*tmp*"))  # atomic writes leave no temp files


def test_real_r2r_ce_record_loads(tmp_path):
    path = tmp_path / "val_unseen.json.gz"
    write_gz(path, {"episodes": [REAL_R2R_CE, {**REAL_R2R_CE, "episode_id": 2, "extra_field": 1}],
                    "instruction_vocab": {"word_list": ["<PAD>"]}})
    first, second = read_episodes(path)
    assert first.episode_id == "1" and first.trajectory_id == 4 and first.scene_id.endswith(".glb")
    assert first.goals[0].radius == 3.0 and len(first.reference_path) == 3
    assert first.instruction.instruction_tokens[:2] == [2384, 313]
    assert first.info["geodesic_distance"] == pytest.approx(6.4268, abs=1e-4)
    minimal = {k: REAL_R2R_CE[k] for k in ("episode_id", "scene_id", "start_position", "start_rotation", "goals")}
    minimal["instruction"] = {"instruction_text": "Walk forward."}
    write_gz(path, {"episodes": [minimal]})
    (ep,) = read_episodes(path)
    assert ep.trajectory_id == 0 and len(ep.reference_path) == 2 and ep.instruction.instruction_tokens == []


def test_vlnce_file_dataset_caps_splits(tmp_path):
    (tmp_path / "val_unseen").mkdir()
    write_gz(tmp_path / "val_unseen" / "val_unseen.json.gz",
             {"episodes": [{**REAL_R2R_CE, "episode_id": i} for i in range(10)]})
    ds = DATASETS.build({"name": "vlnce_file", "path_template": str(tmp_path / "{split}" / "{split}.json.gz"),
                         "num_episodes": {"val_unseen": 4}, "seed": 0})
    eps = ds.episodes("val_unseen")
    assert len(eps) == 4 and [int(e.episode_id) for e in eps] == sorted(int(e.episode_id) for e in eps)
    with pytest.raises(ValueError, match="split 'train' is not in num_episodes"):
        ds.episodes("train")


@pytest.mark.parametrize(
    "records, message",
    [
        ([{**REAL_R2R_CE, "start_position": [1.0, "x", 2.0]}], r"episode 1: field 'start_position' must be a list of 3"),
        ([{k: v for k, v in REAL_R2R_CE.items() if k != "goals"}], r"episode 1: field 'goals' is missing"),
        ([{**REAL_R2R_CE, "instruction": {"text": "hi"}}], r"episode 1: field 'instruction' must be an object"),
        ([REAL_R2R_CE, REAL_R2R_CE], r"episode 1: field 'episode_id' is not unique"),
    ],
)
def test_malformed_episode_names_file_episode_and_field(tmp_path, records, message):
    path = tmp_path / "bad.json.gz"
    write_gz(path, {"episodes": records})
    with pytest.raises(EpisodeError, match=message) as err:
        read_episodes(path)
    assert str(path) in str(err.value)


def test_malformed_files(tmp_path):
    not_gzip = tmp_path / "plain.json.gz"
    not_gzip.write_text("{}")
    with pytest.raises(EpisodeError, match="plain.json.gz: not a readable gzip file"):
        read_episodes(not_gzip)
    no_list = tmp_path / "nolist.json.gz"
    write_gz(no_list, {"episodes": {}})
    with pytest.raises(EpisodeError, match="nolist.json.gz: field 'episodes' must be a list"):
        read_episodes(no_list)
    with pytest.raises(EpisodeError, match="missing.json.gz: episode file not found"):
        read_episodes(tmp_path / "missing.json.gz")
    gt = tmp_path / "x_gt.json.gz"
    write_gz(gt, {"7": {"actions": [0]}})
    with pytest.raises(EpisodeError, match="episode 7: field 'locations'"):
        read_ground_truth(gt)
