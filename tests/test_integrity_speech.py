"""Bad audio through the real CLI (issue 8 §7): every malformed WAV file is one line on stderr
naming the bad value and what would be valid, exit status 2, before any decoding — and the file
itself is left as it was."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("pocketsphinx", reason="pocketsphinx is not installed")
ROOT = Path(__file__).resolve().parents[1]


def wav(
    channels: int = 1,
    rate: int = 16_000,
    bits: int = 16,
    data: bytes = b"\0\0" * 1600,
    fmt_code: int = 1,
    fmt_len: int = 16,
    data_size: int | None = None,
) -> bytes:
    """A RIFF/WAVE file with the header fields given (valid by default)."""
    align = channels * bits // 8
    fmt = struct.pack("<HHIIHH", fmt_code, channels, rate, rate * align, align, bits)[:fmt_len]
    size = len(data) if data_size is None else data_size
    body = b"WAVE" + b"fmt " + struct.pack("<I", len(fmt)) + fmt
    body += b"data" + struct.pack("<I", size) + data
    return b"RIFF" + struct.pack("<I", len(body)) + body


# name, file bytes, what the one line must contain
ROWS = [
    ("20-byte header", wav()[:20], ["ends inside its fmt chunk", "0 of 16 bytes"]),
    ("0 channels", wav(channels=0), ["declares 0 channels", "expected 1 to 32"]),
    ("1 Hz", wav(rate=1), ["sample rate of 1 Hz", "expected 8000 to 192000 Hz"]),
    ("0 Hz", wav(rate=0), ["sample rate of 0 Hz", "expected 8000 to 192000 Hz"]),
    ("7999 Hz", wav(rate=7_999), ["7999 Hz", "expected 8000 to 192000 Hz"]),
    ("1 MHz", wav(rate=1_000_000), ["1000000 Hz", "expected 8000 to 192000 Hz"]),
    ("0-bit samples", wav(bits=0), ["0-bit samples", "expected one of 8, 16, 24, 32, 64"]),
    ("8-byte fmt chunk", wav(fmt_len=8), ["fmt chunk of 8 bytes", "expected at least 16"]),
    ("no fmt chunk", b"RIFF\x04\0\0\0WAVE", ["no fmt chunk"]),
    ("empty file", b"", ["is not a WAV file", "0 bytes", "RIFF/WAVE"]),
    ("text", b"hello, robot\n", ["is not a WAV file", "RIFF/WAVE"]),
    ("unknown format", wav(fmt_code=99), ["not a readable WAV file", "PCM or float"]),
    ("hours declared", wav(data_size=2**31), ["declares 67109 s", "at most 600 s"]),
]


def hear(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run(
        [sys.executable, "-m", "perturb_robot", "hear", *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        check=False,
    )


@pytest.mark.parametrize("name, content, expected", ROWS, ids=[r[0] for r in ROWS])
def test_bad_wav_is_one_line_and_exit_2(tmp_path, name, content, expected):
    path = tmp_path / "bad.wav"
    path.write_bytes(content)
    done = hear(str(path))
    assert done.returncode == 2, done
    lines = done.stderr.splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith("hear: ") and str(path) in lines[0], lines[0]
    for part in expected:
        assert part in lines[0], lines[0]
    assert "Traceback" not in done.stderr and done.stdout == ""
    assert path.read_bytes() == content  # the input is untouched


def test_a_bad_file_among_good_ones_stops_before_decoding(tmp_path):
    good = tmp_path / "good.wav"
    good.write_bytes(wav())
    bad = tmp_path / "bad.wav"
    bad.write_bytes(wav(rate=1))
    done = hear(str(good), str(bad))
    assert done.returncode == 2 and done.stdout == ""  # nothing decoded, nothing printed
    assert len(done.stderr.splitlines()) == 1 and "bad.wav" in done.stderr


@pytest.mark.parametrize("kind", ["missing", "directory"])
def test_missing_or_directory_is_one_line(tmp_path, kind):
    path = tmp_path / "x.wav"
    if kind == "directory":
        path.mkdir()
    done = hear(str(path))
    assert done.returncode == 2 and len(done.stderr.splitlines()) == 1, done
    assert "does not exist or is not a file" in done.stderr


def test_a_valid_header_is_heard(tmp_path):
    path = tmp_path / "ok.wav"
    path.write_bytes(wav(rate=8_000))  # silence at the lowest rate accepted
    done = hear(str(path))
    assert done.returncode == 0, done
    assert done.stdout.strip().endswith("-> say again (nothing heard)")
