"""``perturb-robot hardware selftest``: check a table — handshake and firmware version, every light
pattern acknowledged (and, where the board can be read back, shown), ping latency, and a prompt
to press each of the ten buttons."""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable

from perturb_robot.hardware.link import BoardLink

SIDES = {"H": "human", "R": "robot"}


def light_patterns() -> list[tuple[int, ...]]:
    """Each fire through 0–4 alone, then all fires at each level, then all off."""
    out = []
    for fire, level in itertools.product(range(5), range(5)):
        out.append(tuple(level if i == fire else 0 for i in range(5)))
    out += [(lv,) * 5 for lv in range(5)]
    return [*dict.fromkeys(out), (0, 0, 0, 0, 0)]


def selftest(
    url: str,
    *,
    pings: int = 20,
    button_timeout: float = 10.0,
    prompt: Callable[[str], None] = print,
    buttons: bool = True,
) -> dict:
    """Run the checks against the board at ``url``; returns a JSON-ready report."""
    report: dict = {"url": url, "ok": False}
    link = BoardLink(url)
    try:
        hello = link.open()
        report["handshake"] = {
            "proto": hello.proto,
            "fw_version": hello.fw_version,
            "nfires": hello.nfires,
        }
        bad = []
        patterns = light_patterns()
        for p in patterns:
            applied = link.show(p)
            if tuple(applied) != p:
                bad.append({"sent": list(p), "acked": list(applied)})
        report["lights"] = {"patterns": len(patterns), "mismatched": bad}
        rtts = [link.ping() for _ in range(pings)]
        rtts.sort()
        report["ping_ms"] = {"p50": 1e3 * rtts[len(rtts) // 2], "max": 1e3 * rtts[-1]}
        pressed = {}
        if buttons:
            for who, fire in itertools.product("HR", range(5)):
                prompt(f"press the {SIDES[who]} button of fire {'ABCDE'[fire]}")
                deadline = time.monotonic() + button_timeout
                got = None
                while got is None and time.monotonic() < deadline:
                    ev = link.next_press(timeout=max(0.0, deadline - time.monotonic()))
                    if ev is not None and (ev.who, ev.fire) == (who, fire):
                        got = ev
                pressed[f"{who}{fire}"] = got is not None
        report["buttons"] = pressed
        report["stats"] = link.stats.summary()
        report["ok"] = not bad and all(pressed.values())
    finally:
        link.close()
    return report
