import pytest

from decovln.core.artifacts import artifact_path, atomic_write_text, building, config_hash, is_complete


def test_config_hash_ignores_key_order():
    assert config_hash({"a": 1, "b": {"c": 2}}) == config_hash({"b": {"c": 2}, "a": 1})
    assert config_hash({"a": 1}) != config_hash({"a": 2})


def test_building_is_atomic(tmp_path):
    target = artifact_path(tmp_path, "demos", {"n": 1})
    with pytest.raises(RuntimeError):
        with building(target, key={"n": 1}) as tmp:
            (tmp / "part.bin").write_bytes(b"half")
            raise RuntimeError("killed")
    assert not target.exists() and list(target.parent.iterdir()) == []
    with building(target, key={"n": 1}) as tmp:
        (tmp / "part.bin").write_bytes(b"whole")
    assert is_complete(target) and (target / "part.bin").read_bytes() == b"whole"


def test_atomic_write_leaves_no_temp(tmp_path):
    atomic_write_text(tmp_path / "x.json", "{}")
    assert [p.name for p in tmp_path.iterdir()] == ["x.json"]
