"""pocketsphinx's acoustic model files, read and checked before pocketsphinx sees them.

pocketsphinx stops the process (a C ``FATAL`` line, or a segmentation fault) on a parameter file
it cannot parse, and loads some bad ones silently. A model folder given to the recognizer is
therefore read here first, with the rules pocketsphinx's own readers apply (sphinxbase
``bio.c``, ``ms_gauden.c``, ``tmat.c``, ``ms_senone.c``), and refused in one line.

SphinxTrain files (``means``, ``variances``, ``transition_matrices``): an ``s3`` header ending in
``endhdr``, a byte-order mark (0x11223344, either order), 32-bit counts, then float32 values; when
the header says ``chksum0 yes`` a last word holds a checksum of every word after the mark
(s ← rotl(s, 20) + w, mod 2³²). ``sendump`` (quantized mixture weights): length-prefixed header
strings up to a zero length, the codeword and senone counts, then one byte per weight.
"""

from __future__ import annotations

import functools
import struct
from pathlib import Path

import numpy as np

from perturb_robot._jit import njit
from perturb_robot.errors import InvalidParameterError

#: The files of a model folder the recognizer uses, by file name (pocketsphinx's option names).
MODEL_FILES = {"means": "mean", "variances": "var", "transition_matrices": "tmat",
               "sendump": "sendump"}  # fmt: skip


def _bad(path: Path, why: str) -> InvalidParameterError:
    return InvalidParameterError(
        f"acoustic model file {str(path)!r} {why}: expected files as adapt.py writes them"
    )


@njit
def _checksum(words):
    """sphinxbase's checksum of 32-bit words: s ← rotl(s, 20) + w (mod 2³²)."""
    mask = np.uint64(0xFFFFFFFF)
    s = np.uint64(0)
    for w in words:
        s = ((((s << np.uint64(20)) & mask) | (s >> np.uint64(12))) + np.uint64(w)) & mask
    return s


def _s3_words(path: Path) -> tuple[np.ndarray, int | None]:
    """A SphinxTrain file's 32-bit words after the byte-order mark, in this machine's order, and
    the checksum stored after them where the header promises one (:func:`_verified`)."""
    raw = path.read_bytes()
    end = raw.find(b"endhdr\n")
    if not raw.startswith(b"s3\n") or end < 0:
        raise _bad(path, "is not a SphinxTrain parameter file (no s3 header)")
    body = raw[end + 7 :]
    order = {b"\x44\x33\x22\x11": "<", b"\x11\x22\x33\x44": ">"}.get(body[:4], "")
    if not order:
        raise _bad(path, "has no byte-order mark after its header")
    if len(body) % 4:
        raise _bad(path, f"ends {len(body) % 4} bytes into a word: truncated")
    words = np.frombuffer(body[4:], f"{order}u4").astype(np.uint32)
    if b"chksum0 yes" not in raw[:end]:
        return words, None
    if not len(words):
        raise _bad(path, "is truncated (no checksum)")
    return words[:-1], int(words[-1])


def _verified(path: Path, words: np.ndarray, stored: int | None) -> np.ndarray:
    """``words``, once their checksum matches the one stored (counts checked before it, so that
    a file cut short is called that)."""
    if stored is not None and (got := int(_checksum(words))) != stored:
        raise _bad(path, f"fails its checksum (stored {stored:08x}, computed {got:08x})")
    return words


def read_s3_gaussians(path: Path) -> tuple[tuple[int, ...], np.ndarray]:
    """A SphinxTrain Gaussian file (``means``, ``variances``): its shape (codebooks, streams,
    densities, then each stream's length) and its values (float32)."""
    w, stored = _s3_words(path)
    if len(w) < 4 or not 0 < w[1] <= 64 or len(w) < 4 + int(w[1]):
        raise _bad(path, "is truncated or not Gaussians")
    n_mgau, n_feat, n_density = (int(x) for x in w[:3])
    veclen = [int(x) for x in w[3 : 3 + n_feat]]
    blk, data = int(w[3 + n_feat]), w[4 + n_feat :]
    if blk != n_mgau * n_density * sum(veclen) or len(data) != blk:
        raise _bad(path, f"holds {len(data)} values where its counts say {blk}: truncated or "
                         f"not Gaussians")  # fmt: skip
    _verified(path, w, stored)
    return (n_mgau, n_feat, n_density, *veclen), data.view(np.float32)


def read_s3_array(path: Path) -> tuple[tuple[int, int, int], np.ndarray]:
    """A SphinxTrain 3-D array file (``transition_matrices``: matrices × from-states ×
    to-states): its shape and its values (float32)."""
    w, stored = _s3_words(path)
    if len(w) < 4:
        raise _bad(path, "is truncated")
    d1, d2, d3, n = (int(x) for x in w[:4])
    if n != d1 * d2 * d3 or len(w) - 4 != n:
        raise _bad(path, f"holds {len(w) - 4} values where its counts say {d1}×{d2}×{d3}: "
                         "truncated")  # fmt: skip
    return (d1, d2, d3), _verified(path, w, stored)[4:].view(np.float32)


def read_sendump_bytes(path: Path) -> tuple[dict[str, int], np.ndarray]:
    """A ``sendump`` file's header fields and its weights as stored (one byte each, stream ×
    codeword × senone); refuses a file cut short."""
    data = path.read_bytes()
    pos = 0

    def word() -> int:
        nonlocal pos
        if pos + 4 > len(data):
            raise _bad(path, f"ends inside its header ({len(data)} bytes): truncated")
        (v,) = struct.unpack_from("<I", data, pos)
        pos += 4
        return v

    header: dict[str, int] = {}
    while (n := word()) != 0:
        if n > 4096 or pos + n > len(data):
            raise _bad(path, "has a header string past its end: truncated or not a sendump")
        parts = data[pos : pos + n - 1].decode("latin-1").split()
        pos += n
        if len(parts) == 2 and parts[1].isdigit():
            header[parts[0]] = int(parts[1])
    n_codewords, n_senones = word(), word()
    expected = header.get("feature_count", 0) * n_codewords * n_senones
    if "feature_count" not in header or len(data) - pos != expected:
        raise _bad(path, f"holds {len(data) - pos} bytes of weights, expected {expected}: "
                         "truncated")  # fmt: skip
    weights = np.frombuffer(data, np.uint8, offset=pos)
    return header, weights.reshape(header["feature_count"], n_codewords, n_senones)


def model_entries(folder: Path) -> dict[str, Path]:
    """The entries of ``folder`` named as model files (:data:`MODEL_FILES`): files, or anything
    else under those names (a folder, a broken link), for :func:`check_model_files` to refuse."""
    paths = {name: folder / name for name in MODEL_FILES}
    return {name: p for name, p in paths.items() if p.exists() or p.is_symlink()}


def own_model() -> Path:
    """pocketsphinx's own en-us acoustic model folder (the one adapt.py adapts)."""
    from pocketsphinx import get_model_path

    return Path(get_model_path()) / "en-us" / "en-us"


def _read(path: Path) -> tuple[tuple[int, ...], np.ndarray | None]:
    """A model file's shape and (but for ``sendump``) its values."""
    if path.name in ("means", "variances"):
        return read_s3_gaussians(path)
    if path.name == "transition_matrices":
        return read_s3_array(path)
    return read_sendump_bytes(path)[1].shape, None


@functools.cache
def _own_shape(name: str) -> tuple[int, ...]:
    return _read(own_model() / name)[0]


def check_model_files(files: dict[str, Path]) -> None:
    """Refuse acoustic model files (by name, :data:`MODEL_FILES`) that pocketsphinx would stop
    the process on or would load into nonsense: not SphinxTrain files, cut short, failing their
    checksum, shaped otherwise than pocketsphinx's own en-us model's (its other files are used
    beside them), values not finite, a variance not positive (means and variances swapped, say)
    or a transition probability outside [0, 1]."""
    for name, path in files.items():
        if name not in MODEL_FILES or path.name != name:
            raise InvalidParameterError(
                f"acoustic model file {str(path)!r}: expected one of {sorted(MODEL_FILES)}"
            )
        if not path.is_file():
            raise _bad(path, "is not a file (a folder, or a link to nothing)")
        if name == "sendump":
            with open(path, "rb") as fh:
                if b"BEGIN FILE FORMAT DESCRIPTION" not in fh.read(64):
                    raise _bad(path, "is not a SphinxTrain parameter file (no format description)")
        shape, values = _read(path)
        if shape != (own := _own_shape(name)):
            raise _bad(path, f"is shaped {shape} where pocketsphinx's en-us model's is {own}")
        if values is None:
            continue
        if not np.isfinite(values).all():
            raise _bad(path, "holds values that are not finite")
        if name == "variances" and (low := float(values.min())) <= 0.0:
            raise InvalidParameterError(
                f"acoustic model file {str(path)!r} holds a variance of {low:g}: expected all "
                "positive (are means and variances swapped?)"
            )
        if name == "transition_matrices" and not ((values >= 0) & (values <= 1)).all():
            raise _bad(path, "holds transition probabilities outside [0, 1]")
