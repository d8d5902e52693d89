"""Log :class:`~mjcoop.sim.result.Result` objects to rerun (``.rrd`` files or a live viewer).

Everything is sent by columns (``send_columns``) on one ``sim_time`` timeline (a rerun
*duration* timeline, nanoseconds, taken from the ``time_s`` trace), never by per-step
``log`` calls. See ``docs/rerun.md`` for the entity-path scheme and the blueprint layout.

Units of the stored scalars: SI, except two conversions done for display, which the
series names say (``[km/h]``, ``[bar]``):

* every trace whose unit is ``m/s`` is stored in km/h (``value * 3.6``);
* every trace whose unit is ``Pa`` is stored in bar (``value / 1e5``).

Everything else (slip, N, N m, m/s^2, rad, rad/s, friction coefficients, integer codes)
is stored as recorded. The 3D scene is in metres, world frame right-handed, z up.

No network: this module sets ``TELEMETRY_ENABLED=false`` (the switch the installed
rerun SDK reads for its OpenTelemetry export) before it imports rerun, writes files
through a ``RecordingStream`` of its own (never the global one), and only
:func:`stream` opens a connection or spawns a viewer, and only when asked to.
"""


from __future__ import annotations

import os

# Must happen before rerun is imported: the SDK's tracing reads it at first use, the
# native side at start-up. rerun 0.41 has no `RERUN_TELEMETRY_ENABLED`; its usage
# analytics live in the viewer/CLI only (config file, `rerun analytics disable`).
TELEMETRY_ENV = {"TELEMETRY_ENABLED": "false"}
os.environ.update(TELEMETRY_ENV)
CLI_NO_ANALYTICS_ENV = {"CI": "true"}
"""Extra environment for a ``rerun`` CLI/viewer subprocess: rerun's analytics pipeline
stays off when ``CI`` is set (any value). Not applied to this process."""


from mjcoop.outputs.rerun.layout import (
    EYE_DIRECTION,
    blueprint,
    expected_extent,
    path_extent,
)
from mjcoop.outputs.rerun.live import LIVE_RATE_HZ, LiveStream
from mjcoop.outputs.rerun.record import log_result, save_rrd, stream
from mjcoop.outputs.rerun.series import entity_paths
from mjcoop.outputs.rerun.style import (
    APPLICATION_ID,
    RATE_3D_HZ,
    SURFACE_COLORS,
    TIMELINE,
)

__all__ = [
    "APPLICATION_ID",
    "CLI_NO_ANALYTICS_ENV",
    "EYE_DIRECTION",
    "LIVE_RATE_HZ",
    "LiveStream",
    "RATE_3D_HZ",
    "SURFACE_COLORS",
    "TELEMETRY_ENV",
    "TIMELINE",
    "blueprint",
    "entity_paths",
    "expected_extent",
    "path_extent",
    "log_result",
    "save_rrd",
    "stream",
]
