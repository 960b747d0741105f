"""Voice instructions on the robot: a WAV file → instruction text, offline (the paper runs an ASR
model on the robot). Needs the ``robot`` extra (``pip install 'decovln[robot]'``: pocketsphinx,
which ships its US-English acoustic model, dictionary and language model)."""

from __future__ import annotations

import os
import wave
from math import gcd
from pathlib import Path

import numpy as np

SAMPLE_RATE = 16000  # what pocketsphinx's en-us model expects


def read_wav(path: str | os.PathLike) -> np.ndarray:
    """Mono int16 samples at ``SAMPLE_RATE`` (other rates resampled, stereo averaged)."""
    from scipy.signal import resample_poly

    try:
        with wave.open(str(path), "rb") as wav:
            if wav.getsampwidth() != 2:
                raise ValueError(f"{path}: {8 * wav.getsampwidth()}-bit WAV; robot.instruction_wav must be 16-bit PCM")
            rate, channels = wav.getframerate(), wav.getnchannels()
            samples = np.frombuffer(wav.readframes(wav.getnframes()), dtype=np.int16)
    except (wave.Error, EOFError) as exc:
        raise ValueError(f"{path}: not a PCM WAV file ({exc})") from None
    audio = samples.reshape(-1, channels).mean(axis=1)
    if rate != SAMPLE_RATE:
        g = gcd(SAMPLE_RATE, rate)
        audio = resample_poly(audio, SAMPLE_RATE // g, rate // g)
    return np.clip(np.round(audio), -32768, 32767).astype(np.int16)


def transcribe(path: str | os.PathLike) -> str:
    """The words pocketsphinx hears in a WAV file (lower case; empty when it hears none)."""
    if not Path(path).is_file():
        raise FileNotFoundError(f"robot.instruction_wav={path}: no such file")
    try:
        from pocketsphinx import Decoder
    except ImportError:
        raise RuntimeError("robot.instruction_wav needs the offline recogniser: pip install 'decovln[robot]' "
                           "(pocketsphinx)") from None
    decoder = Decoder(samprate=SAMPLE_RATE, loglevel="FATAL")
    decoder.start_utt()
    decoder.process_raw(read_wav(path).tobytes(), full_utt=True)
    decoder.end_utt()
    hypothesis = decoder.hyp()
    return hypothesis.hypstr.strip() if hypothesis is not None else ""
