"""The user's hands at a manual rig, for the firmware in the loop: placing known weights.

The firmware has no load changer, so ``bench sensor-cal`` asks the user to place each mass
and press Enter (:func:`bench.sensor_cal_cli.prompt_user`). These pure helpers read what
such a prompt asks for and the commands ``bench emulate --firmware`` takes on its stdin
(``load <grams>``, ``load off``), so a test, a benchmark or a person can play the hands.
"""

from __future__ import annotations

import re

from bench.errors import BenchError

_ASKED = re.compile(r"so that (?P<grams>[0-9.]+) g rests on every sensor")
_PLATES_BACK = "put the motor plates back"
PROMPT_END = "press Enter"
"""Every weight prompt ends so."""


class HandsCommandError(BenchError):
    """A line on ``bench emulate --firmware``'s stdin that is not a weight command."""


def weights_asked(prompt: str) -> tuple[bool, float | None]:
    """(True, grams) for a prompt that asks for ``grams`` on every sensor, (True, None) for
    one that asks for the weights off and the plates back, (False, None) for other text."""
    if PROMPT_END not in prompt:
        return False, None
    found = _ASKED.search(prompt)
    if found:
        return True, float(found["grams"])
    return (True, None) if _PLATES_BACK in prompt else (False, None)


def parse_command(line: str) -> float | None:
    """``load <grams>`` -> grams, ``load off`` -> None; anything else raises."""
    words = line.split()
    if len(words) != 2 or words[0] != "load":
        raise HandsCommandError(f"expected 'load <grams>' or 'load off', got {line.strip()!r}")
    if words[1] == "off":
        return None
    try:
        grams = float(words[1])
    except ValueError as exc:
        raise HandsCommandError(f"load: {words[1]!r} is not a number of grams") from exc
    if not grams >= 0:
        raise HandsCommandError(f"load: {grams} g is not a mass")
    return grams


def command_for(grams: float | None) -> str:
    """The stdin line of ``bench emulate --firmware`` that places ``grams`` (None: off)."""
    return "load off" if grams is None else f"load {float(grams)!r}"
