"""PX4's ESC_STATUS message (MAVLink common, id 291), which the installed pymavlink lacks.

PX4 streams ESC telemetry as ESC_STATUS (``src/modules/mavlink/streams/ESC_STATUS.hpp``:
time_usec = esc_status.timestamp, rpm/voltage/current per ESC, four ESCs per message with
``index`` the first). The pymavlink release this project pins ships a common.xml without it,
so its wire layout is kept here, once, for the SITL that sends it (:mod:`sitl.server`, framed by :mod:`companion.wire`) and the
companion that reads it (:mod:`companion.link`). Pure.

The definition (MAVLink common.xml)::

    <message id="291" name="ESC_STATUS">
      <field type="uint8_t" name="index">Index of the first ESC in this message.</field>
      <field type="uint64_t" name="time_usec" units="us">Timestamp.</field>
      <field type="int32_t[4]" name="rpm" units="rpm">Reported motor RPM from each ESC.</field>
      <field type="float[4]" name="voltage" units="V">Voltage measured from each ESC.</field>
      <field type="float[4]" name="current" units="A">Current measured from each ESC.</field>
    </message>

On the wire the fields are sorted by type size (time_usec, rpm, voltage, current, index);
the CRC extra of this definition is 10 (the X.25 CRC of the name and wire-order fields, as
pymavlink's generator computes it).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

ESC_STATUS_ID = 291
ESC_STATUS_CRC_EXTRA = 10
ESC_STATUS_STRUCT = struct.Struct("<Q4i4f4fB")
"""The full payload in wire order: time_usec, rpm x4, voltage x4, current x4, index."""


def pack_esc_status(
    index: int,
    time_usec: int,
    rpm: Sequence[int],
    voltage_v: Sequence[float],
    current_a: Sequence[float],
) -> bytes:
    """ESC_STATUS's full payload (before MAVLink 2 trims its trailing zeros)."""
    return ESC_STATUS_STRUCT.pack(time_usec, *rpm, *voltage_v, *current_a, index)
