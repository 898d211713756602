"""The attitude path's motor outputs: which report to identify from."""

from __future__ import annotations

MIN_MOTOR_OUTPUT_RATE_HZ = 20.0
"""Motor outputs slower than this say too little about the rate loop's torques: the
attitude path then identifies the mass only."""
MOTOR_OUTPUT_STALE_S = 1.0
"""Motor outputs this much older than the state (vehicle clock) have stopped: said once."""
MOTOR_OUTPUTS_AUTO = "auto"
MOTOR_OUTPUTS_OFF = "off"


FAST_MOTOR_OUTPUT_RATE_HZ = 100.0
"""PWM outputs this fast are preferred to rotor speeds: the lag model on every mixer cycle
beats measured speeds (docs/companion.md); slower, the rotors' own smoothing of the measured
speeds beats the sampled commands."""


def choose_motor_outputs(rates_hz: dict[str, float]) -> tuple[str, str] | None:
    """(message, kind) to identify from, given each motor-output message's rate; None when
    none comes at :data:`MIN_MOTOR_OUTPUT_RATE_HZ`."""
    usable = {m: r for m, r in rates_hz.items() if r >= MIN_MOTOR_OUTPUT_RATE_HZ}
    if not usable:
        return None
    pwm = {m: r for m, r in usable.items() if m != "ESC_STATUS"}
    best_pwm = max(pwm, key=pwm.__getitem__) if pwm else None
    if best_pwm is not None and pwm[best_pwm] >= FAST_MOTOR_OUTPUT_RATE_HZ:
        return best_pwm, "pwm"
    if "ESC_STATUS" in usable:
        return "ESC_STATUS", "rpm"
    assert best_pwm is not None
    return best_pwm, "pwm"
