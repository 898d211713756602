"""The flight log: every MAVLink packet as a tlog, and a CSV table of the control loop.

The tlog is the format pymavlink's ``mavutil`` writes and ``mavlogdump.py`` reads: each
record is an 8-byte big-endian timestamp in microseconds (UNIX epoch) followed by the raw
MAVLink packet. The stamps are the wall clock, or for a lock-step flight (``sim_time``) the
log's start plus the vehicle time elapsed, so that a 22.5 s lock-step flight spans 22.5 s of
log time however fast it was flown, and log tools' rates and plots are the vehicle's. The table has one row per control tick: time, phase, reference,
state, command, saturation, parameter estimates, the diagonal of the identifier's P, and
events (failsafes) in their own column.

Both files are written as the flight goes and flushed to the operating system at least every
:data:`FLUSH_INTERVAL_S` of the caller's clock, so a process that is killed loses at most
that much; nothing is rewritten at the end, so a crash leaves a readable prefix. The time is
an input (``now_s``), as everywhere in this package.
"""

from __future__ import annotations

import csv
import io
import math
import struct
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from companion.errors import CompanionError

FLUSH_INTERVAL_S = 0.05
"""Longest time written data stays in the process's buffers (the guarantee is 0.1 s)."""

TLOG_STAMP = struct.Struct(">Q")
USEC_PER_S = 1_000_000

PHI_NAMES = ("Ixx", "Ixy", "Ixz", "Iyy", "Iyz", "Izz", "M")
"""Order of the identified parameters Phi (and of P's diagonal)."""

TABLE_COLUMNS: tuple[str, ...] = (
    "t_s",
    "phase",
    *(f"ref_{a}_nwu_m" for a in "xyz"),
    *(f"ref_v{a}_nwu_m_s" for a in "xyz"),
    "ref_yaw_rad",
    *(f"{a}_nwu_m" for a in "xyz"),
    *(f"v{a}_nwu_m_s" for a in "xyz"),
    "phi_rad",
    "theta_rad",
    "psi_rad",
    *(f"rate_{a}_flu_rad_s" for a in "pqr"),
    "thrust_n",
    *(f"torque_{a}_flu_n_m" for a in "xyz"),
    *(f"motor{i}_thrust_n" for i in range(1, 5)),
    *(f"cmd{i}" for i in range(1, 5)),
    "thrust_norm",
    *(f"q_target_{a}_nwu_flu" for a in "wxyz"),
    *(f"sat{i}" for i in range(1, 5)),
    "mass_kg",
    *(f"{n}_kg_m2" for n in PHI_NAMES[:6]),
    *(f"P_{n}" for n in PHI_NAMES),
    "healthy",
    "event",
)


class FlightLogError(CompanionError, OSError):
    """A log file cannot be created or written."""


NUMBER_FORMAT = "%.9g"
"""How the table writes a number (nine significant digits: float32 telemetry exactly)."""
ROW_NUMBERS = 36
"""Numbers between ``phase`` and the saturation flags (reference .. q_target)."""
ROW_TAIL = 14
"""Numbers after the saturation flags (mass, the six inertias, P's diagonal)."""
_NUMBERS_FORMAT = ",".join([NUMBER_FORMAT] * ROW_NUMBERS)
_TAIL_FORMAT = ",".join([NUMBER_FORMAT] * ROW_TAIL)
_LINE_END = "\r\n"  # what csv.writer ends a row with


def _fmt(value: float) -> str:
    return format(float(value), ".9g")


def _csv_text(text: str) -> str:
    if "," in text or '"' in text or "\n" in text or "\r" in text:
        return '"' + text.replace('"', '""') + '"'
    return text


def table_line(
    t_s: float,
    phase: str,
    numbers: Sequence[float],
    saturated: Sequence[bool],
    tail: Sequence[float],
    healthy: bool,
    event: str = "",
) -> str:
    """One CSV row of the table in :data:`TABLE_COLUMNS` order, with its line end.

    ``numbers`` are the :data:`ROW_NUMBERS` values from ``ref_x_nwu_m`` to
    ``q_target_z_nwu_flu``, ``tail`` the :data:`ROW_TAIL` values from ``mass_kg`` on. One
    %-format per group: formatting number by number costs several times more.
    """
    sat = ",".join(["1" if s else "0" for s in saturated])
    return (
        f"{NUMBER_FORMAT % t_s},{_csv_text(phase)},{_NUMBERS_FORMAT % tuple(numbers)},{sat},"
        f"{_TAIL_FORMAT % tuple(tail)},{'1' if healthy else '0'},{_csv_text(event)}{_LINE_END}"
    )


class _Flusher:
    """Flush a file when the caller's clock says the interval has passed."""

    def __init__(self, handle: io.IOBase, interval_s: float) -> None:
        self.handle = handle
        self.interval_s = interval_s
        self.last_flush_s = -math.inf
        self.dirty = False

    def wrote(self, now_s: float) -> None:
        self.dirty = True
        self.poll(now_s)

    def poll(self, now_s: float) -> None:
        if self.dirty and now_s - self.last_flush_s >= self.interval_s:
            self.flush(now_s)

    def flush(self, now_s: float) -> None:
        self.handle.flush()
        self.last_flush_s = now_s
        self.dirty = False


class _LogFile:
    """A log file flushed on the caller's clock (``_handle``, ``_flusher``)."""

    _handle: io.IOBase
    _flusher: _Flusher

    def poll(self, now_s: float) -> None:
        """Flush if data has waited a full interval."""
        self._flusher.poll(now_s)

    def close(self) -> None:
        """Flush and close."""
        if not self._handle.closed:
            self._handle.flush()
            self._handle.close()


class TlogWriter(_LogFile):
    """Writes MAVLink packets with their timestamps in the tlog format."""

    def __init__(self, path: str | Path, flush_interval_s: float = FLUSH_INTERVAL_S) -> None:
        """Create (or truncate) the tlog at ``path``."""
        self.path = Path(path)
        try:
            self._handle = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise FlightLogError(f"cannot create tlog {self.path}: {exc.strerror}") from exc
        self._flusher = _Flusher(self._handle, flush_interval_s)
        self.packets = 0

    def write(self, packet: bytes, wall_s: float, now_s: float | None = None) -> None:
        """Append one raw packet stamped ``wall_s`` (UNIX seconds); ``now_s`` is the clock
        the flush interval is measured on (defaults to ``wall_s``)."""
        usec = int(wall_s * USEC_PER_S) & ~3  # as mavutil stamps it
        self._handle.write(TLOG_STAMP.pack(usec) + bytes(packet))
        self.packets += 1
        self._flusher.wrote(wall_s if now_s is None else now_s)

    def write_many(
        self, packets: Sequence[bytes], wall_s: float, now_s: float | None = None
    ) -> None:
        """Append several raw packets (one datagram's) with the same stamp, in one write."""
        stamp = TLOG_STAMP.pack(int(wall_s * USEC_PER_S) & ~3)
        self._handle.write(stamp + stamp.join(packets))
        self.packets += len(packets)
        self._flusher.wrote(wall_s if now_s is None else now_s)


@dataclass(frozen=True)
class TableRow:
    """What one control tick logs, in the paper's frames (see :data:`TABLE_COLUMNS`)."""

    t_s: float
    phase: str
    ref_pos_nwu_m: np.ndarray
    ref_vel_nwu_m_s: np.ndarray
    ref_yaw_rad: float
    pos_nwu_m: np.ndarray
    vel_nwu_m_s: np.ndarray
    euler_rad: np.ndarray
    rate_flu_rad_s: np.ndarray
    thrust_n: float
    torque_flu_n_m: np.ndarray
    motor_thrust_n: np.ndarray
    commands: np.ndarray
    thrust_norm: float
    q_target_nwu_flu: np.ndarray
    saturated: np.ndarray
    mass_kg: float
    inertia_kg_m2: np.ndarray
    p_diagonal: np.ndarray | None
    healthy: bool
    event: str = ""

    def _groups(self) -> tuple[list[float], list[bool], list[float]]:
        inertia = np.asarray(self.inertia_kg_m2, dtype=float)
        phi6 = [
            inertia[0, 0],
            inertia[0, 1],
            inertia[0, 2],
            inertia[1, 1],
            inertia[1, 2],
            inertia[2, 2],
        ]
        p_diag = [math.nan] * len(PHI_NAMES) if self.p_diagonal is None else list(self.p_diagonal)
        numbers = [
            *self.ref_pos_nwu_m,
            *self.ref_vel_nwu_m_s,
            self.ref_yaw_rad,
            *self.pos_nwu_m,
            *self.vel_nwu_m_s,
            *self.euler_rad,
            *self.rate_flu_rad_s,
            self.thrust_n,
            *self.torque_flu_n_m,
            *self.motor_thrust_n,
            *self.commands,
            self.thrust_norm,
            *self.q_target_nwu_flu,
        ]
        return (
            [float(v) for v in numbers],
            list(self.saturated),
            [float(v) for v in (self.mass_kg, *phi6, *p_diag)],
        )

    def cells(self) -> list[str]:
        """The row as CSV cells in :data:`TABLE_COLUMNS` order."""
        numbers, saturated, tail = self._groups()
        return [
            _fmt(self.t_s),
            self.phase,
            *map(_fmt, numbers),
            *["1" if s else "0" for s in saturated],
            *map(_fmt, tail),
            "1" if self.healthy else "0",
            self.event,
        ]

    def line(self) -> str:
        """The row as one CSV line (see :func:`table_line`)."""
        numbers, saturated, tail = self._groups()
        return table_line(self.t_s, self.phase, numbers, saturated, tail, self.healthy, self.event)


class TableWriter(_LogFile):
    """Writes the per-tick CSV table with a header line."""

    def __init__(self, path: str | Path, flush_interval_s: float = FLUSH_INTERVAL_S) -> None:
        """Create (or truncate) the table at ``path`` and write its header."""
        self.path = Path(path)
        try:
            self._handle = open(self.path, "w", newline="", encoding="utf-8")  # noqa: SIM115
        except OSError as exc:
            raise FlightLogError(f"cannot create table {self.path}: {exc.strerror}") from exc
        self._writer = csv.writer(self._handle)
        self._writer.writerow(TABLE_COLUMNS)
        self._handle.flush()
        self._flusher = _Flusher(self._handle, flush_interval_s)
        self.rows = 0

    def write(self, row: TableRow, now_s: float) -> None:
        """Append one row; ``now_s`` is the clock the flush interval is measured on."""
        self.write_line(row.line(), now_s)

    def write_line(self, line: str, now_s: float) -> None:
        """Append one row already formatted by :func:`table_line`."""
        self._handle.write(line)
        self.rows += 1
        self._flusher.wrote(now_s)


def log_paths(base: str | Path) -> tuple[Path, Path]:
    """The tlog and CSV paths for ``--log BASE`` (a ``.tlog``/``.csv`` suffix is dropped)."""
    base = Path(base)
    if base.suffix in (".tlog", ".csv"):
        base = base.with_suffix("")
    return base.with_name(base.name + ".tlog"), base.with_name(base.name + ".csv")


class FlightLog:
    """The tlog and the table of one flight, flushed together.

    With ``sim_time`` the tlog is stamped in vehicle time (see the module's docstring): the
    caller reports it with :meth:`vehicle_time`; the wall clock passed with each packet then
    only places the log's start."""

    def __init__(
        self, base: str | Path, flush_interval_s: float = FLUSH_INTERVAL_S, sim_time: bool = False
    ) -> None:
        """Create ``BASE.tlog`` and ``BASE.csv`` (the directory must exist)."""
        self.sim_time = sim_time
        self._epoch_s: float | None = None
        self._vehicle_t0_s: float | None = None
        self._vehicle_dt_s = 0.0
        self.tlog_path, self.table_path = log_paths(base)
        self.tlog = TlogWriter(self.tlog_path, flush_interval_s)
        try:
            self.table = TableWriter(self.table_path, flush_interval_s)
        except FlightLogError:
            self.tlog.close()
            raise

    def vehicle_time(self, t_s: float) -> None:
        """The vehicle's clock now (its telemetry's time): the stamp of what follows, with
        ``sim_time``."""
        if self._vehicle_t0_s is None:
            self._vehicle_t0_s = t_s
        self._vehicle_dt_s = max(self._vehicle_dt_s, t_s - self._vehicle_t0_s)

    def stamp_s(self, wall_s: float) -> float:
        """The tlog stamp (UNIX s) of a packet logged at ``wall_s``."""
        if not self.sim_time:
            return wall_s
        if self._epoch_s is None:
            self._epoch_s = wall_s
        return self._epoch_s + self._vehicle_dt_s

    def packet(self, packet: bytes, wall_s: float, now_s: float) -> None:
        """Log one MAVLink packet (either direction)."""
        self.tlog.write(packet, self.stamp_s(wall_s), now_s)

    def packets(self, packets: Sequence[bytes], wall_s: float, now_s: float) -> None:
        """Log the packets of one datagram (either direction), stamped alike."""
        self.tlog.write_many(packets, self.stamp_s(wall_s), now_s)

    def row(self, row: TableRow, now_s: float) -> None:
        """Log one control tick."""
        self.table.write(row, now_s)

    def row_line(self, line: str, now_s: float) -> None:
        """Log one control tick already formatted by :func:`table_line`."""
        self.table.write_line(line, now_s)

    def poll(self, now_s: float) -> None:
        """Flush whatever has waited a full interval."""
        self.tlog.poll(now_s)
        self.table.poll(now_s)

    def close(self) -> None:
        """Flush and close both files."""
        self.tlog.close()
        self.table.close()


def read_tlog(path: str | Path) -> Iterator[tuple[int, bytes]]:
    """(usec, packet) pairs of a tlog; a truncated last record (a killed writer) is dropped.

    Packet boundaries come from the MAVLink framing (v1 0xFE or v2 0xFD start byte).
    """
    data = Path(path).read_bytes()
    pos = 0
    while pos + TLOG_STAMP.size + 2 <= len(data):
        (usec,) = TLOG_STAMP.unpack_from(data, pos)
        start = pos + TLOG_STAMP.size
        magic, payload_len = data[start], data[start + 1]
        if magic == 0xFD:
            signed = start + 2 < len(data) and data[start + 2] & 0x01
            size = 10 + payload_len + 2 + (13 if signed else 0)
        elif magic == 0xFE:
            size = 6 + payload_len + 2
        else:
            return
        if start + size > len(data):
            return
        yield usec, data[start : start + size]
        pos = start + size


def read_table(path: str | Path) -> list[dict[str, str]]:
    """The rows of a table as dicts; a truncated last line (a killed writer) is dropped."""
    text = Path(path).read_text(encoding="utf-8")
    lines = text.splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):
        lines = lines[:-1]
    reader = csv.DictReader(lines)
    return [row for row in reader if None not in row and None not in row.values()]


def table_columns(rows: Sequence[Mapping[str, str]], names: Sequence[str]) -> np.ndarray:
    """Numeric columns of table rows as an (n_rows, len(names)) float array."""
    return np.array([[float(r[n]) for n in names] for r in rows], dtype=float).reshape(
        len(rows), len(names)
    )
