"""Offline speech: the spoken command language and its parser, recognizers (pocketsphinx, vosk),
audio sources and endpointing, text-to-speech (espeak-ng, flite), ``hear`` and the accuracy
benchmark. Heavy engines are imported only when a recognizer or source is made."""
