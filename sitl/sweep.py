"""Parameter-error sweeps of closed-loop flights, on a local process pool or a Dask cluster.

The grid is pure: :func:`sweep_points` turns a :class:`SweepSpec` into flight configurations,
each with a stable key. The shell runs them (:func:`run_sweep`), appends one JSON line per
finished point to the results file as it arrives (flushed and synced, so an interrupted sweep
keeps everything it finished) and, on resume, skips the keys already in the file.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, TextIO

from companion.controllers import CONTROLLER_NAMES
from companion.progress import Progress
from companion.vehicle import PARAM_ERROR_TARGETS
from sitl.errors import SweepError
from sitl.harness import FlightConfig, run_flight

DEFAULT_ERRORS = tuple(round(-0.4 + 0.1 * i, 2) for i in range(13))
"""-40 % .. +80 % in 10 % steps, as the paper's Figs. 8-9."""
CONTROLLERS = CONTROLLER_NAMES


@dataclass(frozen=True)
class SweepSpec:
    """The grid: every combination of the tuples below is one flight.

    Attributes:
        errors: initial relative errors of the nominal parameters (0.3 = 30 % too large).
        targets: which parameters the error applies to ("all" = mass and inertia together).
        controllers: "inverse-dynamics" and/or "state-feedback".
        adaptive: True (identification on) and/or False.
        turbulence: wind levels, "none", "light", "moderate" or "severe".
        seeds: one flight per seed for each other combination.
        base: every other flight setting (duration, vehicle files, rates, output path).
    """

    errors: tuple[float, ...] = DEFAULT_ERRORS
    targets: tuple[str, ...] = ("all",)
    controllers: tuple[str, ...] = CONTROLLERS
    adaptive: tuple[bool, ...] = (True, False)
    turbulence: tuple[str, ...] = ("none",)
    seeds: tuple[int, ...] = (0, 1, 2)
    base: FlightConfig = field(default_factory=FlightConfig)

    def __post_init__(self) -> None:
        for name in ("errors", "targets", "controllers", "adaptive", "turbulence", "seeds"):
            if not getattr(self, name):
                raise SweepError(f"sweep grid: {name} is empty")
        for e in self.errors:
            if not e > -1.0:
                raise SweepError(f"sweep grid: parameter error {e} must be > -1")
        for t in self.targets:
            if t not in PARAM_ERROR_TARGETS:
                raise SweepError(f"sweep grid: unknown target {t!r}, one of {PARAM_ERROR_TARGETS}")
        for c in self.controllers:
            if c not in CONTROLLERS:
                raise SweepError(f"sweep grid: unknown controller {c!r}, one of {CONTROLLERS}")


@dataclass(frozen=True)
class SweepPoint:
    """One flight of the grid and the key that names it in the results file."""

    key: str
    config: FlightConfig


def point_key(config: FlightConfig) -> str:
    """A stable, readable name of a flight's grid coordinates."""
    mode = "adaptive" if config.adaptive else "fixed"
    return (
        f"{config.controller}/{mode}/{config.param_error_target}{config.param_error:+.3f}"
        f"/{config.turbulence}/seed{config.seed}"
    )


def sweep_points(spec: SweepSpec) -> list[SweepPoint]:
    """Every flight of the grid, in a fixed order."""
    out = []
    for controller in spec.controllers:
        for adaptive in spec.adaptive:
            for target in spec.targets:
                for error in spec.errors:
                    for turbulence in spec.turbulence:
                        for seed in spec.seeds:
                            config = replace(
                                spec.base,
                                controller=controller,
                                adaptive=adaptive,
                                param_error_target=target,
                                param_error=float(error),
                                turbulence=turbulence,
                                seed=int(seed),
                                record=False,
                            )
                            out.append(SweepPoint(point_key(config), config))
    return out


def run_point(point: SweepPoint) -> dict[str, Any]:
    """Fly one point and return its result row (a JSON-ready dict). Runs in a worker."""
    result = run_flight(point.config)
    return {"key": point.key, "config": _config_dict(point.config), "summary": result.summary}


def _config_dict(config: FlightConfig) -> dict[str, Any]:
    return {k: v for k, v in asdict(config).items() if _is_json_scalar(v)}


def _is_json_scalar(value: Any) -> bool:
    return value is None or isinstance(value, bool | int | float | str)


def parse_result_line(line: bytes) -> dict[str, Any]:
    """One results line as its row; ValueError saying why it is not one."""
    row = json.loads(line.decode("utf-8"))
    if not isinstance(row, dict):
        raise ValueError("not a JSON object")
    if not isinstance(row.get("key"), str) or not isinstance(row.get("summary"), dict):
        raise ValueError('no "key" string and "summary" object')
    return row


def read_results(path: Path) -> list[dict[str, Any]]:
    """Rows of a results file, each checked; :class:`SweepError` names the first bad line.

    Only a last line without its newline that is not a row is taken for a torn write (the
    sweep was killed mid-write) and dropped; a complete last row without its newline counts.
    """
    if not path.exists():
        return []
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise SweepError(f"cannot read results {path}: {exc.strerror or exc}") from exc
    lines = data.split(b"\n")
    rows = []
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            rows.append(parse_result_line(line))
        except ValueError as exc:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
            if number == len(lines):  # the unterminated tail: a torn write
                break
            raise SweepError(f"{path}:{number}: not a result row: {exc}") from exc
    return rows


class ResultWriter:
    """Appends result rows as JSON lines, each flushed and synced as it is written."""

    def __init__(self, path: Path) -> None:
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        self._trim_torn_tail()
        self._file: TextIO = path.open("a", encoding="utf-8")

    def _trim_torn_tail(self) -> None:
        """End the file with a newline: a complete last row keeps its place, a torn one goes."""
        if not self.path.exists():
            return
        data = self.path.read_bytes()
        if not data or data.endswith(b"\n"):
            return
        keep = data.rfind(b"\n") + 1
        try:
            parse_result_line(data[keep:])
        except ValueError:
            with self.path.open("r+b") as f:
                f.truncate(keep)
            return
        with self.path.open("ab") as f:
            f.write(b"\n")

    def write(self, row: dict[str, Any]) -> None:
        """Append one row durably."""
        self._file.write(json.dumps(row, sort_keys=True) + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        """Close the file."""
        self._file.close()


@dataclass(frozen=True)
class SweepOutcome:
    """What a sweep did: points in the grid, newly flown, skipped on resume, and totals."""

    points: int
    flown: int
    skipped: int
    vehicle_s: float
    wall_s: float
    output: str


def _local_results(points: Sequence[SweepPoint], workers: int) -> Iterator[dict[str, Any]]:
    if workers <= 1:
        for p in points:
            yield run_point(p)
        return
    with ProcessPoolExecutor(max_workers=workers) as pool:
        pending: set[Future] = set()
        queue = iter(points)
        # Keep a bounded number in flight so an interrupt loses little queued work.
        for p in queue:
            pending.add(pool.submit(run_point, p))
            if len(pending) >= 2 * workers:
                break
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                yield fut.result()
                nxt = next(queue, None)
                if nxt is not None:
                    pending.add(pool.submit(run_point, nxt))


def _dask_results(points: Sequence[SweepPoint], scheduler: str) -> Iterator[dict[str, Any]]:
    try:
        from distributed import Client, as_completed
    except ImportError as exc:
        raise SweepError(
            "--scheduler needs Dask's distributed scheduler: pip install 'asymquad[sweep]'"
        ) from exc
    try:
        client = Client(scheduler, timeout="10s")
    except (OSError, ValueError) as exc:  # ValueError: not an address
        raise SweepError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from exc
    try:
        futures = client.map(run_point, list(points), pure=False)
        for fut in as_completed(futures):
            yield fut.result()
    finally:
        client.close()


def _check_resumable(rows: list[dict[str, Any]], points: list[SweepPoint], output: Path) -> None:
    by_key = {p.key: _config_dict(p.config) for p in points}
    for row in rows:
        wanted = by_key.get(row.get("key"))
        flown = row.get("config", {})
        if wanted is None:
            continue
        differ = sorted(k for k in wanted if k in flown and flown[k] != wanted[k])
        if differ:
            were = ", ".join(f"{k}={flown[k]!r}" for k in differ)
            now = ", ".join(f"{k}={wanted[k]!r}" for k in differ)
            raise SweepError(
                f"{output}: {row['key']} was flown with {were}; this sweep has {now}. "
                "Resume with the same settings, or choose another file"
            )


def run_sweep(
    spec: SweepSpec,
    output: Path,
    workers: int = 1,
    scheduler: str | None = None,
    resume: bool = False,
    on_row: Callable[[dict[str, Any]], None] | None = None,
    progress: Progress | None = None,
) -> SweepOutcome:
    """Fly every point of ``spec`` not already in ``output`` (with ``resume``), appending rows.

    Without ``resume`` an existing results file is an error rather than silently mixed in;
    with it, a finished row flown with other settings than its point's (another start,
    duration, output, vehicle file...) is an error too.
    """
    points = sweep_points(spec)
    if output.exists() and output.stat().st_size > 0 and not resume:
        raise SweepError(f"{output} exists: pass --resume to continue it, or choose another file")
    rows = read_results(output) if resume else []
    _check_resumable(rows, points, output)
    finished = {row["key"] for row in rows}
    todo = [p for p in points if p.key not in finished]
    start = time.perf_counter()
    writer = ResultWriter(output)
    vehicle_s = 0.0
    flown = 0
    try:
        results: Iterable[dict[str, Any]]
        results = _dask_results(todo, scheduler) if scheduler else _local_results(todo, workers)
        if progress is not None:
            progress.total = len(todo)
        for row in results:
            writer.write(row)
            flown += 1
            vehicle_s += float(row["summary"].get("sim_s", 0.0))
            if on_row is not None:
                on_row(row)
            if progress is not None:
                progress.advance()
    finally:
        writer.close()
    return SweepOutcome(
        points=len(points),
        flown=flown,
        skipped=len(points) - len(todo),
        vehicle_s=vehicle_s,
        wall_s=time.perf_counter() - start,
        output=str(output),
    )
