"""Speech in the participant's page (optional per participant): the browser's microphone as
16 kHz mono PCM over a websocket, cut into utterances and recognized on the server with the
project's recognizer and command language (:mod:`perturb_robot.hardware.speech`).

Nothing heard counts by itself: each recognized utterance is shown on the page as "I heard: …"
with the answer it would give to the open question; the participant confirms it with one click
(or Enter), or corrects it by clicking another answer. What was heard is kept with the prompt.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterator
from functools import partial
from typing import Any

import numpy as np

from perturb_robot.domains.fire import HOUSES, WAIT
from perturb_robot.hardware.speech.audio import AudioSource, check_chunk
from perturb_robot.web.channel import Channel

#: Most audio buffered from a page before older chunks are dropped (about 8 s at 16 kHz).
MAX_QUEUED_CHUNKS = 64


class PageMicrophone(AudioSource):
    """Audio pushed from a page (int16, 16 kHz mono), read as an :class:`AudioSource`."""

    def __init__(self) -> None:
        self._queue: queue.Queue[np.ndarray | None] = queue.Queue(MAX_QUEUED_CHUNKS)
        self._pending = np.zeros(0, np.int16)
        self._closed = False

    def push(self, pcm: bytes) -> None:
        """One chunk of little-endian int16 samples from the page (odd trailing bytes dropped)."""
        if self._closed:
            return
        samples = np.frombuffer(pcm[: len(pcm) // 2 * 2], dtype="<i2").astype(np.int16)
        try:
            self._queue.put_nowait(samples)
        except queue.Full:  # the recognizer fell behind: keep the newest audio
            try:
                self._queue.get_nowait()
            except queue.Empty:
                pass
            self._queue.put_nowait(samples)

    def chunks(self, chunk_samples: int = 1024) -> Iterator[np.ndarray]:
        check_chunk(chunk_samples)
        while True:
            while len(self._pending) >= chunk_samples:
                out, self._pending = self._pending[:chunk_samples], self._pending[chunk_samples:]
                yield out
            item = self._queue.get()
            if item is None:
                if len(self._pending):
                    yield self._pending
                return
            self._pending = np.concatenate([self._pending, item])

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._queue.put(None)


def _index(letter: str | None) -> int | None:
    if letter is None:
        return None
    return WAIT if letter == "WAIT" else HOUSES.index(letter)


def answer_for(kind: str, command: Any) -> dict | None:
    """The page answer a spoken command gives to a prompt of ``kind``, or None if it fits not."""
    if command is None:
        return None
    h, r = _index(command.human), _index(command.robot)
    if kind == "initiate":
        if command.kind == "suggest" and h is not None and r is not None:
            return {"type": "suggest", "human": h, "robot": r}
        if command.kind in ("update", "suggest") and h is not None:
            return {"type": "update", "human": h}
    elif kind == "respond":
        if command.kind == "accept":
            return {"type": "accept"}
        if command.kind == "reject" and h is not None:
            return {"type": "reject", "human": h}
    elif kind == "choose" and h is not None and command.kind in ("update", "choose", "suggest"):
        return {"type": "choose", "human": h}
    return None


class PageListener:
    """Recognizes a page's microphone stream in a thread; each utterance becomes a proposal on
    the participant's open prompt (:meth:`Channel.hear`)."""

    def __init__(self, channel: Channel, recognizer=None) -> None:
        self.channel = channel
        self.mic = PageMicrophone()
        self._recognizer = recognizer
        self.heard: list[dict] = []
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="page-speech", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        from perturb_robot.hardware.speech.recognizer import make_recognizer

        try:
            rec = self._recognizer or make_recognizer()
        except Exception as exc:  # shown on the page: speech is unavailable, clicks still work
            self.error = exc
            self.channel.show(speech_error=str(exc))
            return
        try:
            for hyp in rec.listen(self.mic):
                command = hyp.command
                entry = {"text": hyp.text, "command": None if command is None else command.kind}
                self.heard.append(entry)
                self.channel.hear(hyp.text, partial(answer_for, command=command))
        finally:
            if self._recognizer is None:
                rec.close()

    def push(self, pcm: bytes) -> None:
        self.mic.push(pcm)

    def close(self) -> None:
        self.mic.close()
        self._thread.join(5.0)
