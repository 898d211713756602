"""The rate-loop gains of ``companion fly --write-rate-params`` and ``--apply-rate-params``:
the flight controller's gains scaled to the identified inertia (the pure scaling is
companion.rate_params), written to a parameter file for review or set on the landed and
disarmed vehicle and read back. A problem is said on stderr in one line and recorded in the
flight's result; it never changes the flight's exit code.
"""

from __future__ import annotations

import sys
from typing import Any

from companion.errors import CompanionError

DISARMED_HEARTBEAT_WAIT_S = 3.0
"""How long --apply-rate-params waits for a heartbeat that says disarmed."""


def inertia_not_identified(
    output: str, adaptive: bool, motor_outputs: dict[str, Any] | None
) -> str | None:
    """Why a flight identified no inertia (None when it did): without adaptation nothing is,
    and on the attitude path only the motor outputs the stack reports tell the torques (the
    estimate is then the belief flown, whatever its error)."""
    if not adaptive:
        return "not adaptive: no inertia identified"
    if output == "attitude" and not (motor_outputs or {}).get("used"):
        return (
            "the inertia was not identified (attitude path without usable motor outputs: "
            "the mass only)"
        )
    return None


def proposed_rate_gains(
    stack: str,
    identified: Any,
    healthy: bool | None,
    nominal_inertia: Any,
    not_identified: str | None = None,
) -> dict[str, float]:
    """The stack's rate gains scaled to the identified moments (companion.rate_params);
    RateParamsError when there is no healthy estimate to scale them to, or the flight
    identified none (``not_identified`` says why, :func:`inertia_not_identified`)."""
    from companion.rate_params import RateParamsError, scaled_rate_gains

    if not_identified is not None:
        raise RateParamsError(not_identified)
    if identified is None or not healthy:
        raise RateParamsError("no healthy inertia estimate")
    ident = [float(identified[i][i]) for i in range(3)]
    tuned = [float(nominal_inertia[i][i]) for i in range(3)]
    return scaled_rate_gains(stack, ident, tuned)


def apply_rate_params(
    link: Any, report: Any, nominal: Any, not_identified: str | None = None
) -> dict[str, Any]:
    """Set the proposed rate gains on the vehicle, each read back, once it has landed and
    disarmed; what was set (or why not: ``not_identified``, a flight that identified no
    inertia, sets nothing) for the result."""

    done: dict[str, Any] = {"applied": {}, "error": None}
    vehicle = link.vehicle
    # the heartbeat that says disarmed may still be on its way after the disarm's ACK
    deadline = link.clock() + DISARMED_HEARTBEAT_WAIT_S
    while vehicle is not None and vehicle.armed and link.clock() < deadline:
        link.recv(0.05)
    if report.outcome != "landed and disarmed" or vehicle is None or vehicle.armed:
        done["error"] = f"not landed and disarmed ({report.outcome})"
    else:
        est = report.identified
        try:
            gains = proposed_rate_gains(
                report.extra.get("autopilot", "px4"),
                None if est is None else est.inertia_kg_m2,
                None if est is None else est.healthy,
                nominal.inertia_kg_m2,
                not_identified,
            )
            for name, value in gains.items():
                done["applied"][name] = link.set_param(name, value)
        except CompanionError as exc:
            done["error"] = str(exc)
    if done["error"]:
        print(f"companion fly: rate parameters not applied: {done['error']}", file=sys.stderr)
    return done


def write_rate_params(path: str, result: dict[str, Any]) -> dict[str, Any]:
    """Write the rate-loop gains scaled to the identified inertia (companion.rate_params)
    for the flight's stack; returns what was done, for the result (a problem is said on
    stderr in one line and nothing is written)."""
    from companion.rate_params import write_parameter_file

    ident = result.get("identified")
    stack = result.get("autopilot", "px4")
    done: dict[str, Any] = {"path": path, "written": False}
    try:
        gains = proposed_rate_gains(
            stack,
            None if ident is None else ident["inertia_kg_m2"],
            result.get("identifier_healthy"),
            result["nominal"]["inertia_kg_m2"],
            inertia_not_identified(
                result["output"], result["adaptive"], result.get("motor_outputs")
            ),
        )
        write_parameter_file(path, stack, gains)
        done["written"] = True
    except CompanionError as exc:
        done["reason"] = str(exc)
    if not done["written"]:
        print(f"companion fly: rate parameters not written: {done['reason']}", file=sys.stderr)
    return done
