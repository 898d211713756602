"""Host windows in board time: the simulated board runs slower than real time, and the host's
windows (settle, average, tare) are wall-clock seconds, so a flow against it is set in board
seconds and stretched by the simulator's measured speed."""

from __future__ import annotations

from dataclasses import dataclass, fields

from bench.client import BenchClient, Limits

SPEED_PROBE_S = 1.5
"""Wall seconds of samples over which the board's speed is measured."""
SLOW_LINK_S = 10.0
"""The client's wall-clock safety windows (late samples, stuck sensor, handshake, replies),
widened for a board that runs slower than real time."""


@dataclass(frozen=True)
class BoardWindows:
    """The windows of a calibration flow, in board seconds. Each is longer than a 20 ms
    servo frame plus the motor's lag, so a new PWM has reached the ESC and settled."""

    cal_settle_s: float = 0.1
    cal_average_s: float = 0.15
    settle_s: float = 0.1
    average_s: float = 0.15
    tare_s: float = 0.15

    def wall(self, board_per_wall: float) -> BoardWindows:
        """The same windows in wall seconds for a board running ``board_per_wall``."""
        if not board_per_wall > 0:
            raise ValueError(f"board speed must be > 0, got {board_per_wall}")
        return BoardWindows(*(getattr(self, f.name) / board_per_wall for f in fields(self)))

    def cli_options(self) -> list[str]:
        """``bench calibrate`` options for these windows."""
        return [
            "--cal-settle", f"{self.cal_settle_s:.3f}", "--cal-average", f"{self.cal_average_s:.3f}",
            "--settle", f"{self.settle_s:.3f}", "--average", f"{self.average_s:.3f}",
            "--tare", f"{self.tare_s:.3f}",
        ]  # fmt: skip


def open_slow_client(port: str, limits: Limits | None = None) -> BenchClient:
    """A quiet client whose wall-clock safety windows allow for a slow simulated board."""
    return BenchClient.open(
        port,
        limits,
        log=lambda text: None,
        ready_timeout_s=SLOW_LINK_S,
        sample_timeout_s=SLOW_LINK_S,
        stuck_window_s=SLOW_LINK_S,
        reply_timeout_s=SLOW_LINK_S,
    )


def board_speed(port: str, wall_s: float = SPEED_PROBE_S) -> float:
    """Board seconds per wall second, from the time stamps of the board's samples."""
    with open_slow_client(port) as client:
        client.stream()
        samples = client.collect(wall_s)
    if len(samples) < 2:
        raise ValueError(f"too few samples in {wall_s} s to time the board")
    board = (samples[-1].sample.t_ms - samples[0].sample.t_ms) / 1000.0
    return board / (samples[-1].host_s - samples[0].host_s)
