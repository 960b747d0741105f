"""Voice instructions (the ``robot`` extra): short recordings made here with festival's US-English
HTS voice (``text2wave -F 16000``), transcribed offline by pocketsphinx."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("pocketsphinx", reason="the robot extra (pip install 'decovln[robot]') is not installed")

from decovln.serve.voice import read_wav, transcribe  # noqa: E402

VOICE = Path(__file__).resolve().parent.parent / "data" / "voice"


@pytest.mark.parametrize(("name", "words"), [
    ("kitchen", {"walk", "forward", "turn", "left", "kitchen", "stop"}),
    ("bedroom", {"go", "into", "bedroom", "next", "red"}),
])
def test_recorded_instruction_is_transcribed(name, words):
    heard = transcribe(VOICE / f"{name}.wav")
    assert words <= set(heard.split()), heard


def test_bad_audio_is_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="robot.instruction_wav"):
        transcribe(tmp_path / "missing.wav")
    (tmp_path / "noise.wav").write_bytes(b"RIFF nonsense")
    with pytest.raises(ValueError, match="not a PCM WAV"):
        read_wav(tmp_path / "noise.wav")
