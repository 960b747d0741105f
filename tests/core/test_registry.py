import subprocess
import sys
import textwrap

import pytest

from decovln.core.interfaces import MEMORY, MemoryStrategy
from decovln.core.registry import Registry, RegistryError
from decovln.core.types import MemorySelection


class Base:
    pass


def make_registry() -> Registry:
    reg = Registry("widget", Base)

    @reg.register("plain")
    class Plain(Base):
        def __init__(self, size: int, color: str = "red") -> None:
            self.size, self.color = size, color

    return reg


def test_build_from_config_node():
    widget = make_registry().build({"name": "plain", "size": 3})
    assert (widget.size, widget.color) == (3, "red")


def test_unknown_name_lists_registered():
    with pytest.raises(RegistryError, match=r"unknown widget 'fancy'.*plain"):
        make_registry().get("fancy")


def test_duplicate_name_fails():
    reg = make_registry()
    with pytest.raises(RegistryError, match="already registered"):

        @reg.register("plain")
        class Other(Base):
            pass


def test_unknown_and_missing_options_are_named():
    reg = make_registry()
    with pytest.raises(RegistryError, match=r"unknown option\(s\) colour; valid options: size, color"):
        reg.build({"name": "plain", "size": 1, "colour": "blue"})
    with pytest.raises(RegistryError, match="missing required option"):
        reg.build({"name": "plain"})


def test_base_class_is_enforced():
    reg = make_registry()
    with pytest.raises(RegistryError, match="must subclass"):

        @reg.register("stray")
        class Stray:
            pass


PLUGIN = '''
from decovln.core.interfaces import MEMORY, MemoryStrategy
from decovln.core.types import MemorySelection

@MEMORY.register("every_other")
class EveryOther(MemoryStrategy):
    def __init__(self, k: int = 8):
        self.k, self.seen = k, []
    def reset(self, instruction_embedding):
        self.seen = []
    def observe(self, record):
        self.seen.append(record.t)
    def select(self):
        return MemorySelection(self.seen[::2][-self.k:])
    nbytes = 0
'''


def test_entry_point_discovery(tmp_path):
    """A separately installed package adds a memory strategy without touching decovln/."""
    (tmp_path / "every_other_plugin").mkdir()
    (tmp_path / "every_other_plugin" / "__init__.py").write_text(PLUGIN)
    dist = tmp_path / "every_other_plugin-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: every-other-plugin\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[decovln.plugins]\nevery_other = every_other_plugin\n")
    code = textwrap.dedent(
        """
        from decovln.core.interfaces import MEMORY
        from decovln.core.types import FrameRecord
        import numpy as np
        mem = MEMORY.build({"name": "every_other", "k": 2})
        mem.reset(None)
        for t in range(7):
            mem.observe(FrameRecord(t=t, rgb=np.zeros((2, 2, 3), np.uint8)))
        print(sorted(MEMORY.names()), mem.select().indices)
        """
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env={"PYTHONPATH": str(tmp_path)}, check=True
    )
    assert "every_other" in out.stdout
    assert out.stdout.strip().endswith("[4, 6]")


def test_builtin_registry_lookup_error_lists_names():
    with pytest.raises(RegistryError, match="registered memory plugins"):
        MEMORY.get("definitely_not_a_strategy")
    assert issubclass(MEMORY.base, MemoryStrategy)
    assert MemorySelection([0, 2]).indices == [0, 2]
