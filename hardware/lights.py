"""What the board shows: three LEDs per fire, as many lit as the intensity (1–3); intensity 0 (no
fire) and 4 (burned out) show no lights.

LED ``i`` belongs to fire ``i // 3`` and is its light ``i % 3`` (the firmware's bit order).
"""

from __future__ import annotations

from collections.abc import Sequence

from perturb_robot.errors import ProtocolError
from perturb_robot.vocabulary import LIGHTS_PER_FIRE, N_FIRES, N_LEVELS, lit_lights

N_LEDS = N_FIRES * LIGHTS_PER_FIRE


class LightsError(ProtocolError):
    """Intensities or an LED pattern of the wrong size or range."""


def lights_for(level: int) -> int:
    """Lit LEDs for one intensity 0–4."""
    if isinstance(level, bool) or not isinstance(level, int) or not 0 <= level < N_LEVELS:
        raise LightsError(f"intensity {level!r}: expected an int 0..{N_LEVELS - 1}")
    return lit_lights(level)


def lights_of(levels: Sequence[int]) -> tuple[int, ...]:
    """Lit LEDs per fire for five intensities."""
    if len(levels) != N_FIRES:
        raise LightsError(f"{list(levels)!r}: expected {N_FIRES} intensities 0..{N_LEVELS - 1}")
    return tuple(lights_for(v) for v in levels)


def led_pattern(levels: Sequence[int]) -> tuple[bool, ...]:
    """The 15 LED states for five intensities."""
    return tuple(k < n for n in lights_of(levels) for k in range(LIGHTS_PER_FIRE))


def lights_from_leds(leds: Sequence[bool]) -> tuple[int, ...]:
    """Lit LEDs per fire from 15 LED states (counting, so a gap in a fire's row still counts)."""
    if len(leds) != N_LEDS:
        raise LightsError(f"{len(leds)} LED states: expected {N_LEDS}")
    return tuple(
        sum(bool(x) for x in leds[f * LIGHTS_PER_FIRE : (f + 1) * LIGHTS_PER_FIRE])
        for f in range(N_FIRES)
    )


def dark() -> tuple[int, ...]:
    """Lights per fire with every LED off."""
    return (0,) * N_FIRES
