"""Typed errors of the SITL: one root, :class:`SitlError`, so a CLI catches only it.

Each module raises its own class (re-exported there, e.g. ``sitl.plant.PlantError``); every
message names the setting or input that is wrong.
"""

from __future__ import annotations


class SitlError(Exception):
    """Base of every error the SITL raises on purpose."""


class PlantError(SitlError):
    """A bad input to the plant (a non-finite command, an impossible state or rate)."""


class WindConfigError(SitlError):
    """A wind configuration entry is out of range; the message names it."""


class SensorError(SitlError):
    """A bad sensor configuration or measurement request; the message names the entry."""


class FlightControllerError(SitlError):
    """A flight-controller configuration that cannot be used (e.g. a parameter out of range)."""


class SimulationError(SitlError):
    """A simulation that cannot be assembled (a rate or start altitude out of range)."""


class ServerError(SitlError):
    """The server cannot start: a bad endpoint, a port in use, an impossible option."""


class HarnessError(SitlError):
    """A flight configuration that cannot be flown; the message names the setting."""


class SweepError(SitlError):
    """A sweep cannot start or go on: bad grid, unreadable results file, lost cluster."""


class ReportError(SitlError):
    """A report cannot be built from what it was given."""


class CliError(SitlError):
    """A command-line value the parser let through but the SITL cannot use."""
