"""What the board says of itself in VER, and the host's verdict on it (pure)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from bench import protocol as p
from bench.errors import HandshakeError


@dataclass(frozen=True)
class BoardInfo(p.Version):
    """What the board said in VER, with where its sensors are."""

    @property
    def sensor_count(self) -> int:
        """Force sensors on the rig, motor after motor."""
        return self.motors * self.sensors_per_motor

    def sensors_of(self, motor: int) -> range:
        """0-based indices of the sensors under ``motor`` (1-based)."""
        first = (motor - 1) * self.sensors_per_motor
        return range(first, first + self.sensors_per_motor)


def board_info_from_reply(reply: p.Message) -> BoardInfo:
    """The board's answer to HELLO as :class:`BoardInfo`; an ERR or another protocol
    version is a :class:`HandshakeError`."""
    if isinstance(reply, p.Err):
        raise HandshakeError(
            f"board refused HELLO,{p.PROTOCOL_VERSION}: {reply.code} {reply.detail}"
        )
    if not isinstance(reply, p.Version):
        raise HandshakeError(f"board answered HELLO with {type(reply).__name__}, not VER")
    if reply.version != p.PROTOCOL_VERSION:
        raise HandshakeError(
            f"board speaks protocol {reply.version}, this host {p.PROTOCOL_VERSION}"
        )
    return BoardInfo(**asdict(reply))
