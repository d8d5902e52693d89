"""A live viewer fed while runs run: the rows recorded so far sent in pieces from the
realtime pacer's idle time (:class:`LiveStream`)."""

from __future__ import annotations

import math
import uuid
from collections.abc import Iterable
from time import perf_counter as _perf_counter
from typing import Any

import numpy as np
import rerun as rr

from mjcoop.outputs.rerun.layout import _panels, blueprint
from mjcoop.outputs.rerun.record import _start, log_result
from mjcoop.outputs.rerun.scene import (
    _chassis_chunk,
    _chassis_frame,
    _log_3d,
    _road_chunk,
    _send_body,
)
from mjcoop.outputs.rerun.series import SeriesWriter, _channels, _static_chunk
from mjcoop.outputs.rerun.style import (
    _CONTROLLER_PATHS,
    _PLANT_PATHS,
    APPLICATION_ID,
    RATE_3D_HZ,
    _as_named,
    _clean,
    _sim_time_ns,
)
from mjcoop.outputs.rerun.text import _log_texts
from mjcoop.sim.result import PLANT_CHANNELS

# --- live view -----------------------------------------------------------------------

LIVE_RATE_HZ = 10.0
"""How often a live view starts sending what a running run recorded since the last time."""


class LiveStream:
    """A viewer that shows runs while they run: one recording, connected before the
    first run, with the layout of :func:`blueprint` for ``names`` (None: one run, no
    prefix; else one prefix per name, as :func:`save_rrd` of a dict).

    :meth:`observer` gives each run its ``RunOptions.observer``; its ``idle(until)`` is
    the realtime pacer's idle task (``hil.runner.run_hil``): it sends the rows recorded
    since its last round, at most ``rate_hz`` rounds a second, in pieces (one entity's
    new rows each) and starts a piece only if the longest piece seen so far fits before
    ``until``. :meth:`finish` sends the rest from the finished :class:`Result` s (the last
    rows, the 3D scene's path and road, the texts), so the viewer ends with the same
    content as :func:`stream` sends, except that a controller's signals are stored on
    their own time base.
    """

    def __init__(self, connect_url: str, names: Iterable[str] | None = None, *,
                 rate_hz: float = LIVE_RATE_HZ,
                 path_extent_m: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)):
        if not isinstance(connect_url, str):
            raise TypeError(f"connect_url must be a str, got {type(connect_url).__name__}")
        self.prefixes = [""] if names is None else [_clean(n) + "/" for n in names]
        self.rate_hz = float(rate_hz)
        self.rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4(),
                                      make_default=False, make_thread_default=False)
        bp = blueprint(self.prefixes, path_extent_m)  # e.g. expected_extent(scenario)
        self.rec.connect_grpc(connect_url, default_blueprint=bp)
        self.rec.send_blueprint(bp, make_active=True, make_default=True)
        _start(self.rec, self.prefixes)
        self.observers: dict[str, _LiveObserver] = {}

    def observer(self, name: str | None = None) -> _LiveObserver:
        """The observer of the run ``name`` (one of ``names``; None when made without)."""
        p = "" if name is None else _clean(name) + "/"
        if p not in self.prefixes:
            raise ValueError(f"live view: no run {name!r} (made for {self.prefixes})")
        obs = self.observers[p] = _LiveObserver(self.rec, p, self.prefixes.index(p),
                                                self.rate_hz)
        return obs

    def finish(self, results: Any, flush_timeout_s: float | None = None) -> None:
        """The finished runs (a Result, or a dict name -> Result like :meth:`save_rrd`'s):
        what was not sent live, then flush and disconnect."""
        for p, r in _as_named(results):
            obs = self.observers.get(p)
            if obs is None or obs.live is None:  # not run live (e.g. lockstep): all of it
                log_result(r, self.rec, p, variant=self.prefixes.index(p)
                           if p in self.prefixes else 0)
            else:
                obs.finish(r)
        if flush_timeout_s is None:
            self.rec.flush()
        else:
            self.rec.flush(timeout_sec=flush_timeout_s)
        self.rec.disconnect()


class _LiveObserver:
    """One run's live sender (see :class:`LiveStream`)."""

    FIRST_PIECE_S = 300e-6
    """The cost assumed for a piece before one has been timed."""
    MARGIN = 1.25
    """A piece starts only if ``MARGIN`` times its typical cost fits before ``until``."""

    def __init__(self, rec: rr.RecordingStream, prefix: str, variant: int, rate_hz: float):
        self.rec = rec
        self.prefix = prefix
        self.variant = variant
        self.period_s = 1.0 / rate_hz if rate_hz > 0 else math.inf
        self.live = None
        self.writer: SeriesWriter | None = None
        self._queue: list[tuple[int, int]] = []
        self._next_s = 0.0
        self.piece_s = None
        """Each piece's typical cost so far (s), by group; the last: the vehicle's 3D."""
        self.rounds = 0
        self.pieces = 0
        self.body_sent = 0  # vehicle transforms sent for the rows below this one

    def start(self, live) -> None:
        """Called by the loop before the first step (``live``: a ``LiveRun``): the series'
        styles, the road and the chassis, before the clock starts."""
        self.live = live
        n_p, n_c = len(live.plant_time_s), len(live.controller_time_s)
        plant = _channels(live.plant, live.units, PLANT_CHANNELS, "other", n_p, _PLANT_PATHS,
                          copy=False)
        ctrl = _channels(live.controller, live.units, None, "controller", n_c,
                         _CONTROLLER_PATHS, copy=False)
        # one group per entity: each is a piece of its own, sent up to its own row
        groups = [(live.plant_time_s, [c]) for c in plant]
        self._ctrl0 = len(groups)
        groups += [(live.controller_time_s, [c]) for c in ctrl]
        self.writer = SeriesWriter(self.rec, self.prefix, self.variant, groups)
        self.writer.statics()
        # sent while the run runs: the series of the main panels (Fig 17/18); the rest
        # (the "more" tab, the series no panel shows) waits for finish()
        shown = {r for _, rels in _panels()[0] for r in rels}
        self._live_groups = [g for g, (_, (c,)) in enumerate(groups) if c.path in shown]
        self.piece_s = np.full(len(groups) + 1, self.FIRST_PIECE_S)
        world = f"{self.prefix}world"
        sc = live.scenario
        ch = sc.vehicle.chassis
        bx, by = _chassis_frame(ch)
        road = _road_chunk(world, sc.road.to_dicts(), {})
        self.rec.send_chunks([_static_chunk(world, rr.ViewCoordinates.RIGHT_HAND_Z_UP),
                              _chassis_chunk(f"{world}/vehicle", ch, bx, by, self.variant,
                                             self.prefix[:-1] or "vehicle"),
                              *([] if road is None else [road])])
        dt = sc.vehicle.sim.timestep_s
        self._body_stride = max(1, round((1.0 / RATE_3D_HZ) / dt))
        self._body = tuple(live.plant[k] for k in ("x_m", "y_m", "z_m", "yaw_rad", "pitch_rad"))

    def idle(self, until: float) -> None:
        """The pacer's idle task: send pieces while the longest one seen fits before
        ``until`` (a ``time.perf_counter()``)."""
        clock = _perf_counter
        now = clock()
        if not self._queue:
            if now < self._next_s or self.live is None:
                return
            self._next_s = now + self.period_s
            n_p, n_c = self.live.plant_rows(), self.live.controller_rows()
            c0 = self._ctrl0
            self._queue = [(g, n_p if g < c0 else n_c) for g in self._live_groups]
            self._queue.append((-1, n_p))
            self._queue.reverse()  # popped from the end: in group order
            self.rounds += 1
        est = self.piece_s
        while self._queue:
            g, rows = self._queue[-1]
            if now + self.MARGIN * est[g] > until:
                return
            self._queue.pop()
            if g < 0:
                self._send_body(rows)
            else:
                self.writer.push(g, rows)
            t = clock()
            # each entity's typical cost (a moving average); a piece the OS preempted
            # counts as two typical ones, so that one preemption does not starve the view
            est[g] = 0.8 * est[g] + 0.2 * min(t - now, 2.0 * est[g])
            self.pieces += 1
            now = t

    def _send_body(self, rows: int) -> None:
        """The vehicle's transforms at the 3D rate (the rows at multiples of the stride,
        as :func:`_log_3d` picks them), up to ``rows`` (the camera follows the car)."""
        s = self._body_stride
        i0 = -(-self.body_sent // s) * s
        if i0 >= rows:
            return
        idx = np.arange(i0, rows, s)
        x, y, z, yaw, pitch = (a[idx] for a in self._body)
        _send_body(self.rec, f"{self.prefix}world/vehicle", _sim_time_ns(self.live.plant_time_s[idx]),
                   x, y, z, yaw, pitch)
        self.body_sent = int(idx[-1]) + 1

    def finish(self, result: Any) -> None:
        """After the run: the last rows, the 3D scene's rest, the texts."""
        live, w = self.live, self.writer
        n_p, n_c = live.plant_rows(), live.controller_rows()
        for g in range(len(w.groups)):
            w.push(g, n_p if g < self._ctrl0 else n_c, final=True)
        ns = _sim_time_ns(np.asarray(result.traces["time_s"], dtype=np.float64))
        _log_3d(self.rec, result, self.prefix, ns, self.variant, RATE_3D_HZ,
                body_from=self.body_sent)
        _log_texts(self.rec, self.prefix, result, w.names())
