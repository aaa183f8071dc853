"""``perturb-robot hardware selftest``: check a table — handshake and firmware version, every light
pattern acknowledged (and, where the board can be read back, shown), ping latency, and a prompt
to press each of the ten buttons.

The checks run in stages (:data:`STAGES`). A stage that cannot finish — the port does not open,
no board answers, the board goes mute or the cable is pulled — ends the test with
:class:`SelftestError`, which names the stage and carries the report found so far (with
``"failed": {"stage", "error"}``), so that a caller can still write it out. The link does not
reconnect by itself here: a board that drops out during a self-test has failed it.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable

from perturb_robot.errors import HardwareError, InvalidParameterError, PerturbRobotError
from perturb_robot.hardware.link import BoardLink, PortOpenError
from perturb_robot.vocabulary import FIRES

SIDES = {"H": "human", "R": "robot"}
STAGES = ("open", "handshake", "lights", "ping", "buttons")
POLL_S = 0.1  # how often the button stage looks at the link while it waits
MAX_BUTTON_TIMEOUT_S = 3600.0


class SelftestError(HardwareError):
    """The self-test stopped at ``stage``; ``report`` is what it had found, ``failed`` included."""

    def __init__(self, stage: str, error: BaseException, report: dict) -> None:
        self.stage, self.report = stage, report
        report["ok"] = False
        report["failed"] = {"stage": stage, "error": str(error), "kind": type(error).__name__}
        super().__init__(f"self-test failed at stage {stage}: {error}")


def light_patterns() -> list[tuple[int, ...]]:
    """Each fire through 0–4 alone, then all fires at each level, then all off."""
    out = []
    for fire, level in itertools.product(range(5), range(5)):
        out.append(tuple(level if i == fire else 0 for i in range(5)))
    out += [(lv,) * 5 for lv in range(5)]
    return [*dict.fromkeys(out), (0, 0, 0, 0, 0)]


def check_button_timeout(value: float) -> float:
    """Seconds to wait for each press: finite, in (0, :data:`MAX_BUTTON_TIMEOUT_S`]."""
    ok = isinstance(value, int | float) and not isinstance(value, bool)
    if not ok or not math.isfinite(value) or not 0 < value <= MAX_BUTTON_TIMEOUT_S:
        raise InvalidParameterError(
            f"button timeout {value!r}: expected seconds in (0, {MAX_BUTTON_TIMEOUT_S:g}]"
        )
    return float(value)


def _wait_for_button(link: BoardLink, who: str, fire: int, timeout: float) -> bool:
    """True once (who, fire) is pressed within ``timeout``; raises if the link drops meanwhile."""
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        if not link.connected:
            link.ping()  # raises LinkDownError naming why the link is down
        ev = link.next_press(timeout=min(POLL_S, left))
        if ev is not None and (ev.who, ev.fire) == (who, fire):
            return True
    return False


def selftest(
    url: str,
    *,
    pings: int = 20,
    button_timeout: float = 10.0,
    prompt: Callable[[str], None] = print,
    buttons: bool = True,
    handshake_s: float | None = None,
) -> dict:
    """Run the checks against the board at ``url``; returns a JSON-ready report, or raises
    :class:`SelftestError` (stage, cause, the report so far)."""
    check_button_timeout(button_timeout)
    if isinstance(pings, bool) or not isinstance(pings, int) or pings < 1:
        raise InvalidParameterError(f"pings={pings!r}: expected an int >= 1")
    report: dict = {"url": url, "ok": False, "stages": []}
    link = (
        BoardLink(url, auto_reconnect=False)
        if handshake_s is None
        else BoardLink(url, auto_reconnect=False, handshake_s=handshake_s)
    )
    stage = "open"
    try:
        try:
            hello = link.open()
        except PortOpenError:
            raise
        except PerturbRobotError:
            stage = "handshake"
            raise
        report["stages"] += ["open", "handshake"]
        report["handshake"] = {
            "proto": hello.proto,
            "protocol": link.protocol,  # negotiated (the board's reply)
            "host_protocol": link.proto,  # the newest this host speaks
            "fw_version": hello.fw_version,
            "nfires": hello.nfires,
            "boot_id": None if hello.boot_id is None else f"{hello.boot_id:04X}",
        }
        stage = "lights"
        bad = []
        patterns = light_patterns()
        for p in patterns:
            applied = link.show(p)
            if tuple(applied) != p:
                bad.append({"sent": list(p), "acked": list(applied)})
        report["lights"] = {"patterns": len(patterns), "mismatched": bad}
        report["stages"].append(stage)
        stage = "ping"
        rtts = sorted(link.ping() for _ in range(pings))
        report["ping_ms"] = {"p50": 1e3 * rtts[len(rtts) // 2], "max": 1e3 * rtts[-1]}
        report["stages"].append(stage)
        stage = "buttons"
        pressed = {}
        if buttons:
            for who, fire in itertools.product("HR", range(5)):
                prompt(f"press the {SIDES[who]} button of fire {FIRES[fire]}")
                pressed[f"{who}{fire}"] = _wait_for_button(link, who, fire, button_timeout)
            report["stages"].append(stage)
        report["buttons"] = pressed
        report["ok"] = not bad and all(pressed.values())
    except PerturbRobotError as err:
        raise SelftestError(stage, err, report) from err
    finally:
        report["stats"] = link.stats.summary()
        report["link_events"] = [f"{e.kind}: {e.text}" for e in link.errors]
        link.close()
    return report
