"""Host windows and safety timeouts for a flow against the simulated board.

The client times its measurement windows and ramps by the board's sample timestamps (see
:mod:`bench.client`), so the windows here are board seconds whatever the simulator's
speed. What stays host time is the patience with a silent board (late samples, replies,
the handshake): the simulator runs at 0.2-1x real time and can stall on a busy machine,
so those are widened."""

from __future__ import annotations

from dataclasses import dataclass

from bench.client import BenchClient, Limits

SLOW_LINK_S = 10.0
"""The client's host-time safety windows (late samples, handshake, replies), widened for
a board that runs slower than real time."""


@dataclass(frozen=True)
class BoardWindows:
    """The windows of a calibration flow, in board seconds. Each is longer than a 20 ms
    servo frame plus the motor's lag, so a new PWM has reached the ESC and settled."""

    cal_settle_s: float = 0.1
    cal_average_s: float = 0.15
    settle_s: float = 0.1
    average_s: float = 0.15
    tare_s: float = 0.15

    def cli_options(self) -> list[str]:
        """``bench calibrate`` options for these windows."""
        return [
            "--cal-settle", f"{self.cal_settle_s:.3f}", "--cal-average", f"{self.cal_average_s:.3f}",
            "--settle", f"{self.settle_s:.3f}", "--average", f"{self.average_s:.3f}",
            "--tare", f"{self.tare_s:.3f}",
        ]  # fmt: skip


def slow_link_options() -> list[str]:
    """``bench calibrate`` options for the host-time safety windows of a slow board."""
    return [
        "--sample-timeout", f"{SLOW_LINK_S:g}", "--ready-timeout", f"{SLOW_LINK_S:g}",
        "--reply-timeout", f"{SLOW_LINK_S:g}",
    ]  # fmt: skip


def open_slow_client(port: str, limits: Limits | None = None) -> BenchClient:
    """A quiet client whose host-time safety windows allow for a slow simulated board."""
    return BenchClient.open(
        port,
        limits,
        log=lambda text: None,
        ready_timeout_s=SLOW_LINK_S,
        sample_timeout_s=SLOW_LINK_S,
        reply_timeout_s=SLOW_LINK_S,
    )
