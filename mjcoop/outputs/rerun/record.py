"""One or several Results into a recording: a ``.rrd`` file written whole (:func:`save_rrd`)
or a live viewer sent the finished runs (:func:`stream`)."""

from __future__ import annotations

import os
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from mjcoop.outputs.files import atomic_path
from mjcoop.outputs.rerun.layout import _make_blueprint, blueprint, path_extent
from mjcoop.outputs.rerun.scene import _log_3d
from mjcoop.outputs.rerun.series import SeriesWriter, _result_channels
from mjcoop.outputs.rerun.style import (
    APPLICATION_ID,
    RATE_3D_HZ,
    _as_named,
    _norm_prefix,
    _sim_time_ns,
)
from mjcoop.outputs.rerun.text import _log_texts

# --- public API --------------------------------------------------------------------


def log_result(
    result: Any,
    rec: rr.RecordingStream,
    prefix: str = "",
    *,
    variant: int = 0,
    rate_3d_hz: float = RATE_3D_HZ,
) -> dict[str, str]:
    """Log one Result into ``rec`` under ``prefix`` (e.g. ``"coop/"``), by columns.

    ``variant`` picks the colour shade (0: first run, 1: second run of a compare, lighter
    and thinner). Returns entity path -> series name of the time series written.
    """
    if not isinstance(rec, rr.RecordingStream):
        raise TypeError(f"rec must be a rerun.RecordingStream, got {type(rec).__name__}")
    if "time_s" not in result.traces:
        raise ValueError("result.traces has no 'time_s'")
    p = _norm_prefix(prefix)
    t = np.asarray(result.traces["time_s"], dtype=np.float64)
    if t.ndim != 1:
        raise ValueError(f"time_s must be 1-D, got shape {t.shape}")
    n = len(t)
    ns = _sim_time_ns(t)
    writer = SeriesWriter(rec, p, variant, [(t, _result_channels(result, n))])
    writer.statics()
    writer.push(0, n, final=True)
    written = writer.names()
    _log_3d(rec, result, p, ns, variant, rate_3d_hz)
    _log_texts(rec, p, result, written)
    return written


def _new_recording(named: list[tuple[str, Any]]) -> rr.RecordingStream:
    # explicit stream, never made the global/thread default, so recordings don't mix
    return rr.RecordingStream(
        APPLICATION_ID, recording_id=uuid.uuid4(), make_default=False, make_thread_default=False
    )


def _start(rec: rr.RecordingStream, prefixes: list[str]) -> None:
    rec.send_recording_name(" vs ".join(p[:-1] for p in prefixes) if prefixes[0] else "mjcoop run")
    rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)


def _log_all(rec: rr.RecordingStream, named: list[tuple[str, Any]]) -> None:
    _start(rec, [p for p, _ in named])
    for i, (p, r) in enumerate(named):
        log_result(r, rec, p, variant=i)


def save_rrd(results: Any, path: str | os.PathLike[str], *, blueprint: bool = True) -> Path:
    """Write one Result, or a dict name -> Result (prefix ``name/``), to an .rrd file.

    The default blueprint (:func:`blueprint`) goes into the file unless ``blueprint=False``.
    Nothing is spawned and nothing touches the network.
    """
    named = _as_named(results)
    out = Path(path)
    # written whole or not at all: a temporary file beside the target, renamed at the end
    with atomic_path(out) as tmp:
        rec = _new_recording(named)
        bp = _make_blueprint([p for p, _ in named], path_extent(results)) if blueprint else None
        rec.save(tmp, default_blueprint=bp)
        try:
            _log_all(rec, named)
        finally:
            rec.flush()
            rec.disconnect()  # closes the file sink and writes the footer
    return out


def stream(
    results: Any, *, spawn: bool = False, connect_url: str | None = None,
    flush_timeout_s: float | None = None,
) -> rr.RecordingStream:
    """Send to a live viewer: ``spawn=True`` starts one (``rerun`` on PATH); otherwise
    connect over gRPC to ``connect_url`` (None: the SDK's default,
    ``rerun+http://127.0.0.1:9876/proxy``). Returns the recording stream.
    ``flush_timeout_s``: give up (rerun raises RuntimeError) if the viewer has not taken
    everything by then; None waits as long as it takes.
    """
    if spawn and connect_url is not None:
        raise ValueError("pass spawn=True or connect_url, not both")
    if connect_url is not None and not isinstance(connect_url, str):
        raise TypeError(f"connect_url must be a str, got {type(connect_url).__name__}")
    named = _as_named(results)
    rec = _new_recording(named)
    bp = blueprint([p for p, _ in named], path_extent(results))
    if spawn:
        rec.spawn(default_blueprint=bp)
    else:
        rec.connect_grpc(connect_url, default_blueprint=bp)
    # a viewer keeps the last layout per application id; make this one active
    rec.send_blueprint(bp, make_active=True, make_default=True)
    _log_all(rec, named)
    if flush_timeout_s is None:
        rec.flush()
    else:
        rec.flush(timeout_sec=flush_timeout_s)
    return rec
