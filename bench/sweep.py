"""PWM sweeps: per motor, steps up and back down, every sample logged to CSV as it arrives.

Pure part: :class:`SweepSettings` and :func:`plan` (which steps, in which order). Shell:
:func:`run_sweep` drives a :class:`~bench.client.BenchClient`, writes one CSV row per sample
(flushed per row, so a lost port keeps every row already measured) and a manifest beside the
CSV (``<csv>.json``) listing the steps done, which ``resume=True`` continues from.

With ``dwell_s``, the sweep opens by leaving the plates to settle on the sensors that long
(disarmed, not logged). Per motor: an opening tare (disarmed, the plate's weight alone);
with ``dwell_s`` a dwell (the motor held at ``dwell_pwm_us`` that long, logged as phase
``dwell``: the FSRs' creep measured at constant force, :mod:`bench.creep`); then each
step: ramp at the slew limit, a settle window, an averaging window; after the top, the
steps back down, a ramp to the minimum and a closing tare. The fit references rising steps
to the opening tare and falling ones to the closing tare, which cancels the sensors'
hysteresis in the tare.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from bench import protocol as p
from bench.client import BenchClient, TimedSample
from bench.errors import SweepFileError
from bench.sensor_cal import SensorCalibration

SWEEP_SCHEMA = "bench-sweep/1"


@dataclass(frozen=True)
class SweepSettings:
    """Range and windows of a sweep (PWM in microseconds, windows in seconds)."""

    pwm_start_us: int = 1100
    pwm_stop_us: int = 2000
    pwm_step_us: int = 50
    settle_s: float = 1.0
    average_s: float = 1.0
    tare_s: float = 1.0
    motors: tuple[int, ...] = (1, 2, 3, 4)
    dwell_s: float = 0.0
    """How long each motor is held at :attr:`dwell_pwm_us` before its steps (0: no dwell,
    no creep correction); about the sensors' creep time constant (a minute for an
    FSR-402) lets the fit measure the creep and take it out."""
    dwell_pwm_us: int | None = None
    """Where the dwell holds the motor (default: the step nearest the middle of the range)."""

    def dwell_at_us(self) -> int:
        """The PWM of the dwell (us)."""
        if self.dwell_pwm_us is not None:
            return self.dwell_pwm_us
        middle = (self.pwm_start_us + self.pwm_stop_us) / 2
        steps = round((middle - self.pwm_start_us) / self.pwm_step_us)
        return min(self.pwm_start_us + steps * self.pwm_step_us, self.pwm_stop_us)

    def validate(self) -> None:
        """Raise :class:`SweepFileError` for an impossible sweep."""
        if self.pwm_step_us <= 0 or self.pwm_stop_us <= self.pwm_start_us:
            raise SweepFileError(
                f"PWM range {self.pwm_start_us}..{self.pwm_stop_us} step {self.pwm_step_us}"
                " must rise with a positive step"
            )
        if min(self.settle_s, self.average_s, self.tare_s) <= 0:
            raise SweepFileError("settle, average and tare windows must be > 0 s")
        if not self.motors or len(set(self.motors)) != len(self.motors):
            raise SweepFileError(f"motors must be distinct, got {self.motors}")
        if self.dwell_s < 0:
            raise SweepFileError(f"the dwell must be >= 0 s, got {self.dwell_s}")
        if not self.pwm_start_us <= self.dwell_at_us() <= self.pwm_stop_us:
            raise SweepFileError(
                f"dwell PWM {self.dwell_at_us()} us outside the sweep's range"
                f" {self.pwm_start_us}..{self.pwm_stop_us}"
            )

    def to_dict(self) -> dict:
        """JSON-ready form."""
        d = asdict(self)
        d["motors"] = list(self.motors)
        return d

    @classmethod
    def from_dict(cls, data: dict) -> SweepSettings:
        """Inverse of :meth:`to_dict`."""
        data = dict(data)
        data["motors"] = tuple(int(m) for m in data["motors"])
        return cls(**data)


@dataclass(frozen=True)
class Step:
    """One step of a motor's sweep: ``index`` counts from 0 over up then down."""

    motor: int
    index: int
    pwm_us: int
    direction: str


def plan(settings: SweepSettings) -> list[Step]:
    """Every step of the sweep, motor after motor: up to the top, then back down."""
    settings.validate()
    ups = list(range(settings.pwm_start_us, settings.pwm_stop_us + 1, settings.pwm_step_us))
    if ups[-1] != settings.pwm_stop_us:
        ups.append(settings.pwm_stop_us)
    downs = list(reversed(ups[:-1]))
    steps = []
    for m in settings.motors:
        seq = [(p, "up") for p in ups] + [(p, "down") for p in downs]
        steps += [Step(m, i, p, d) for i, (p, d) in enumerate(seq)]
    return steps


def csv_header(n_sensors: int) -> list[str]:
    """Column names of the sweep log, units in the names."""
    return [
        "host_time_s",
        "run",
        "motor",
        "step",
        "direction",
        "phase",
        "pwm_us",
        "board_time_ms",
        "armed",
        *(f"adc_{i + 1}_counts" for i in range(n_sensors)),
        "force_n",
        "thrust_n",
        "rpm",
        "voltage_v",
        "current_a",
        "torque_n_m",
    ]


def manifest_path(csv_path: Path) -> Path:
    """Where the manifest of a sweep log lives."""
    return csv_path.with_name(csv_path.name + ".json")


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    tmp.replace(path)


def read_manifest(csv_path: Path) -> dict:
    """The manifest of an existing sweep log, every entry checked (:class:`SweepFileError`
    names the first bad one)."""
    path = manifest_path(csv_path)
    try:
        data = json.loads(path.read_bytes().decode("utf-8"))
    except OSError as exc:
        raise SweepFileError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    except ValueError as exc:  # not UTF-8, not JSON
        raise SweepFileError(f"{path}: not JSON: {exc}") from exc
    if not isinstance(data, dict) or data.get("schema") != SWEEP_SCHEMA:
        raise SweepFileError(f"{path}: not a {SWEEP_SCHEMA} manifest")
    _check_manifest(data, path)
    return data


def _check_manifest(data: dict, path: Path) -> None:
    try:
        settings = SweepSettings.from_dict(data["settings"])
        settings.validate()
    except (KeyError, TypeError, ValueError, SweepFileError) as exc:
        raise SweepFileError(f"{path}: settings: not a sweep's settings ({exc})") from exc
    runs = data.get("runs")
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 0:
        raise SweepFileError(f"{path}: runs: must be a count >= 0, got {runs!r}")
    for name, is_entry in (
        ("done", lambda v: isinstance(v, list) and all(type(i) is int for i in v)),
        ("closed", lambda v: isinstance(v, bool)),
    ):
        table = data.get(name)
        if not isinstance(table, dict):
            raise SweepFileError(f"{path}: {name}: must be a table by motor")
        for motor in settings.motors:
            if not is_entry(table.get(str(motor))):
                raise SweepFileError(f"{path}: {name}.{motor}: missing or malformed")


_OPTIONAL_NUMBERS = frozenset({"step", "thrust_n", "rpm", "voltage_v", "current_a", "torque_n_m"})
_TEXT_COLUMNS = frozenset({"direction", "phase"})


def check_log(csv_path: Path) -> int:
    """Check every row of a sweep log before more is appended to it; the number of sensors
    its header has. :class:`SweepFileError` names the first bad line (not UTF-8, another
    number of fields than the header, a field that is not a number). An unterminated last
    line is not judged: :class:`SweepLog` completes or drops it when it appends."""
    try:
        data = csv_path.read_bytes()
    except OSError as exc:
        raise SweepFileError(f"{csv_path}: cannot read: {exc.strerror or exc}") from exc
    lines = data.split(b"\n")
    header = _decoded(lines[0], csv_path, 1).rstrip("\r").split(",")
    sensors = sum(1 for name in header if name.startswith("adc_"))
    if header != csv_header(sensors):
        raise SweepFileError(f"{csv_path}:1: not a sweep log header")
    for number, raw in enumerate(lines[1:-1], start=2):
        _check_row(_decoded(raw, csv_path, number).rstrip("\r"), header, csv_path, number)
    return sensors


def _decoded(raw: bytes, path: Path, number: int) -> str:
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SweepFileError(f"{path}:{number}: not UTF-8 text (byte {exc.start + 1})") from exc


def _check_row(line: str, header: list[str], path: Path, number: int) -> None:
    (fields,) = csv.reader([line]) if line else ([],)
    if len(fields) != len(header):
        raise SweepFileError(f"{path}:{number}: {len(fields)} fields, the header has {len(header)}")
    for name, value in zip(header, fields, strict=True):
        if name in _TEXT_COLUMNS or (not value and name in _OPTIONAL_NUMBERS):
            continue
        try:
            float(value)
        except ValueError:
            raise SweepFileError(f"{path}:{number}: {name} {value!r} is not a number") from None


def _complete_tail(csv_path: Path, n_fields: int) -> None:
    """End the log with a newline before appending: a last row cut by a crash is dropped, a
    complete one without its newline terminated (appending to it would merge two rows)."""
    data = csv_path.read_bytes()
    if not data or data.endswith(b"\n"):
        return
    keep = data.rfind(b"\n") + 1
    tail = data[keep:].decode("utf-8", errors="replace")
    (fields,) = csv.reader([tail])
    if len(fields) == n_fields:
        with open(csv_path, "ab") as fh:
            fh.write(b"\r\n")
    else:
        with open(csv_path, "r+b") as fh:
            fh.truncate(keep)


def read_log(csv_path: Path) -> list[dict[str, str]]:
    """Rows of a sweep log (a last row cut by a crash is dropped)."""
    try:
        with open(csv_path, newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            rows = []
            for row in reader:
                rows.append(row)
                if None in row:  # more fields than the header: two rows merged
                    raise SweepFileError(
                        f"{csv_path}:{reader.line_num}: more fields than the header"
                    )
            fields = reader.fieldnames or []
    except OSError as exc:
        raise SweepFileError(f"{csv_path}: cannot read: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise SweepFileError(f"{csv_path}: not UTF-8 text (byte {exc.start + 1})") from exc
    if "thrust_n" not in fields:
        raise SweepFileError(f"{csv_path}: not a sweep log (no thrust_n column)")
    if rows and None in rows[-1].values():
        rows.pop()
    return rows


def _opt(value: int | None, scale: float) -> str:
    return "" if value is None else f"{value * scale:.6g}"


class SweepLog:
    """CSV writer that flushes every row."""

    def __init__(self, path: Path, n_sensors: int, append: bool) -> None:
        self.path = path
        if append:
            _complete_tail(path, len(csv_header(n_sensors)))
        self._fh = open(path, "a" if append else "w", newline="", encoding="utf-8")  # noqa: SIM115
        self._w = csv.writer(self._fh)
        if not append:
            self._w.writerow(csv_header(n_sensors))
            self._fh.flush()
        self.rows = 0

    def write(
        self,
        ts: TimedSample,
        run: int,
        step: Step | None,
        motor: int,
        phase: str,
        force_n: float,
        tare_n: float | None,
    ) -> None:
        """One row for one sample."""
        s = ts.sample
        self._w.writerow(
            [
                f"{ts.host_s:.6f}",
                run,
                motor,
                "" if step is None else step.index,
                "" if step is None else step.direction,
                phase,
                s.pwm_us,
                s.t_ms,
                int(s.armed),
                *s.adc,
                f"{force_n:.6f}",
                "" if tare_n is None else f"{force_n - tare_n:.6f}",
                "" if s.rpm is None else s.rpm,
                _opt(s.voltage_mv, 1e-3),
                _opt(s.current_ma, 1e-3),
                _opt(s.torque_unm, 1e-6),
            ]
        )
        self._fh.flush()
        self.rows += 1

    def close(self) -> None:
        """Close the file."""
        self._fh.close()


def check_log_path(csv_path: str | Path, resume: bool) -> None:
    """:class:`SweepFileError` unless ``csv_path`` can take a new sweep (or, with ``resume``,
    continue one): checked before the port is opened, so a mistake costs no handshake."""
    csv_path = Path(csv_path)
    if resume and not csv_path.exists():
        raise SweepFileError(f"{csv_path}: the log is missing; cannot resume")
    if not resume and csv_path.exists():
        raise SweepFileError(f"{csv_path} exists: pass --resume to continue it, or remove it")
    if resume:
        read_manifest(csv_path)
        check_log(csv_path)


def run_sweep(
    client: BenchClient,
    cal: SensorCalibration,
    settings: SweepSettings,
    csv_path: str | Path,
    resume: bool = False,
    progress: Callable[[int, int, str], None] | None = None,
    sensor_cal_path: str | None = None,
) -> Path:
    """Sweep every motor of ``settings``; the caller has confirmed arming already."""
    csv_path = Path(csv_path)
    info = client.info
    if info is None:
        raise SweepFileError("the client has not completed its handshake")
    if len(cal.fits) != info.sensor_count:
        raise SweepFileError(
            f"the calibration has {len(cal.fits)} sensors, the rig {info.sensor_count}"
        )
    if cal.r_m_ohm != info.r_m_ohm:
        raise SweepFileError(
            f"the calibration was made for R_M = {cal.r_m_ohm} ohm, the rig has {info.r_m_ohm}"
        )
    if any(m > info.motors for m in settings.motors):
        raise SweepFileError(f"motors {settings.motors}: the rig has {info.motors}")
    steps = plan(settings)
    if resume:
        manifest = read_manifest(csv_path)
        if SweepSettings.from_dict(manifest["settings"]) != settings:
            raise SweepFileError(
                f"{csv_path}: the log was made with other settings: {manifest['settings']}"
            )
        if not csv_path.exists():
            raise SweepFileError(f"{csv_path}: the log is missing; cannot resume")
        logged_sensors = check_log(csv_path)
        if logged_sensors != info.sensor_count:
            raise SweepFileError(
                f"{csv_path}: the log has {logged_sensors} sensors, the rig {info.sensor_count}"
            )
    else:
        if csv_path.exists():
            raise SweepFileError(f"{csv_path} exists: pass --resume to continue it, or remove it")
        manifest = {
            "schema": SWEEP_SCHEMA,
            "settings": settings.to_dict(),
            "sensor_cal": sensor_cal_path,
            "board": {
                "firmware": info.firmware,
                "r_m_ohm": info.r_m_ohm,
                "adc_max": info.adc_max,
                "sensors_per_motor": info.sensors_per_motor,
            },
            "runs": 0,
            "done": {str(m): [] for m in settings.motors},
            "closed": {str(m): False for m in settings.motors},
        }
    manifest["runs"] += 1
    run = manifest["runs"]
    mpath = manifest_path(csv_path)
    _write_json(mpath, manifest)
    log = SweepLog(csv_path, info.sensor_count, append=resume)
    total = len(steps)
    done_count = sum(len(v) for v in manifest["done"].values())
    if settings.dwell_s > 0 and not resume:
        # The plates were just put back on the sensors (the sensor calibration lifts
        # them): their own creep would rise through the first motor's dwell and read as
        # thrust creep. Disarmed, they settle for a dwell's length first.
        client.discard_samples()
        client.collect(settings.dwell_s)
    try:
        for motor in settings.motors:
            key = str(motor)
            pending = [
                s for s in steps if s.motor == motor and s.index not in manifest["done"][key]
            ]
            if not pending and manifest["closed"][key]:
                continue
            for step in _sweep_motor(client, cal, settings, log, run, motor, pending):
                manifest["done"][key].append(step.index)
                _write_json(mpath, manifest)
                done_count += 1
                if progress is not None:
                    progress(done_count, total, f"motor {motor} {step.pwm_us} us {step.direction}")
            manifest["closed"][key] = True
            _write_json(mpath, manifest)
    finally:
        client.thrust_of = None
        log.close()
    return csv_path


class _RowWriter:
    """Writes the samples of one phase of one motor, with the live thrust."""

    def __init__(self, log: SweepLog, cal: SensorCalibration, run: int, motor: int, sensors: range):
        self.log, self.cal, self.run, self.motor, self.sensors = log, cal, run, motor, sensors
        self.tare_n: float | None = None

    def force_n(self, sample: p.Sample) -> float:
        """Summed calibrated force on the motor's sensors (N)."""
        return self.cal.station_force_n(sample.adc, self.sensors)

    def thrust_n(self, sample: p.Sample) -> float:
        """Force minus the opening tare (N), for the client's thrust limit."""
        return self.force_n(sample) - (self.tare_n or 0.0)

    def phase(self, phase: str, step: Step | None) -> Callable[[TimedSample], None]:
        """A sample callback writing rows of ``phase``."""

        def on(ts: TimedSample) -> None:
            self.log.write(
                ts, self.run, step, self.motor, phase, self.force_n(ts.sample), self.tare_n
            )

        return on


def _sweep_motor(
    client: BenchClient,
    cal: SensorCalibration,
    settings: SweepSettings,
    log: SweepLog,
    run: int,
    motor: int,
    pending: list[Step],
) -> Iterator[Step]:
    """Tare, arm, every pending step (yielded when done), back to minimum, tare, disarm."""
    assert client.info is not None
    rows = _RowWriter(log, cal, run, motor, client.info.sensors_of(motor))
    client.discard_samples()
    window = client.collect(settings.tare_s, rows.phase("tare_open", None))
    rows.tare_n = float(np.mean([rows.force_n(ts.sample) for ts in window])) if window else 0.0
    client.thrust_of = rows.thrust_n
    client.arm()
    if settings.dwell_s > 0 and pending and pending[0].index == 0:
        # Only in a motor's first run: a resumed run has lost the creep history it needs.
        # Before the steps: the creep's low pass starts from the tare, so the dwell sees
        # the whole rise (after them, half up already, it measured kappa to +-50 %, and
        # its creep went into the closing tare the falling steps are referenced to).
        client.ramp_to(motor, settings.dwell_at_us(), rows.phase("settle", None))
        client.collect(settings.dwell_s, rows.phase("dwell", None))
    for step in pending:
        client.ramp_to(motor, step.pwm_us, rows.phase("settle", step))
        client.collect(settings.settle_s, rows.phase("settle", step))
        client.collect(settings.average_s, rows.phase("avg", step))
        yield step
    client.ramp_to(motor, client.limits.pwm_min_us, rows.phase("settle", None))
    client.collect(settings.settle_s, rows.phase("settle", None))
    client.collect(settings.tare_s, rows.phase("tare_close", None))
    client.disarm()
