"""The vehicle file's error: which entry is wrong, and in which file."""

from __future__ import annotations

from companion.errors import CompanionError


class VehicleFileError(CompanionError):
    """A vehicle file is missing, unreadable or has an entry out of range; names the entry."""

    def __init__(self, entry: str, message: str, source: str | None = None) -> None:
        self.entry = entry
        self.message = message
        self.source = source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{entry}: {message}")

    def __reduce__(self) -> tuple:
        # rebuilt from its own arguments, so it crosses a process pool intact
        return (type(self), (self.entry, self.message, self.source))
