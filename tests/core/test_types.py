import math

import numpy as np
import pytest

from decovln.core.geometry import heading_to_quaternion, position_to_xy, quaternion_to_heading, xy_to_position
from decovln.core.types import Episode, EpisodeError, MemorySelection

RECORD = {
    "episode_id": 7,
    "trajectory_id": 3,
    "scene_id": "mp3d/zsNo4HB9uLZ/zsNo4HB9uLZ.glb",
    "start_position": [1.0, 0.1, -2.0],
    "start_rotation": [0, 0.7071, 0, 0.7071],
    "info": {"geodesic_distance": 9.1},
    "goals": [{"position": [3.0, 0.1, -5.0], "radius": 3.0}],
    "instruction": {"instruction_text": "Walk past the sofa.", "instruction_tokens": [5, 8, 2]},
    "reference_path": [[1.0, 0.1, -2.0], [3.0, 0.1, -5.0]],
}


def test_vlnce_record_round_trip():
    ep = Episode.from_dict(RECORD, source="val_unseen.json.gz")
    assert ep.episode_id == "7" and ep.goal_position == [3.0, 0.1, -5.0]
    assert Episode.from_dict(ep.to_dict()) == ep


@pytest.mark.parametrize(
    ("patch", "field"),
    [({"start_position": [1, 2]}, "start_position"), ({"goals": []}, "goals"),
     ({"instruction": {"text": "x"}}, "instruction"), ({"start_rotation": "north"}, "start_rotation")],
)
def test_malformed_record_names_file_episode_field(patch, field):
    with pytest.raises(EpisodeError, match=rf"val\.json\.gz: episode 7: field '{field}'"):
        Episode.from_dict({**RECORD, **patch}, source="val.json.gz")


def test_geometry_round_trip():
    for heading in (0.0, 0.5, math.pi / 2, -2.0, 3.0):
        assert quaternion_to_heading(heading_to_quaternion(heading)) == pytest.approx(heading)
    assert quaternion_to_heading([0, 0, 0, 1]) == pytest.approx(math.pi / 2)  # identity faces -z = +y
    assert np.allclose(position_to_xy(xy_to_position([1.5, -2.0])), [1.5, -2.0])


def test_memory_selection_checks_order():
    with pytest.raises(ValueError, match="strictly increasing"):
        MemorySelection([3, 1])
    with pytest.raises(ValueError, match="token_mask"):
        MemorySelection([1, 2], token_mask=np.ones((1, 4), bool))
