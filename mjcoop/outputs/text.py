"""Text made from results: the readable summary of ``mjcoop brake`` and the JSON of ``--json``
(outputs read results, never the loop)."""

from __future__ import annotations

import json
import math

from mjcoop.sim.result import WHEELS


def jsonable(obj):
    """``obj`` with NaN and infinity as None, tuples as lists (JSON's own values)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    return obj


def dumps(obj) -> str:
    """JSON of results for ``--json`` and file metadata: NaN and infinity as null."""
    return json.dumps(jsonable(obj), allow_nan=False)


def _f(x, fmt="{:.2f}"):
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else fmt.format(x)


def verdict_line(s: dict) -> str:
    """The plausibility verdict on one line: ``VALID stopped`` / ``INVALID spun: ...``."""
    reason = s.get("verdict_reason") or ""
    return f"{'VALID' if s['valid'] else 'INVALID'} {s['outcome']}" + (f": {reason}" if reason else "")


def format_summary(s: dict) -> str:
    """A readable block for ``mjcoop brake``; km/h and g at this edge only. The verdict
    comes first, on its own line."""
    lines = [
        f"verdict         {verdict_line(s)}",
        f"scenario        {s['scenario']}  (controller {s['controller']}, road {s['road']})",
        f"initial speed   {s['initial_speed_kmh']:.1f} km/h",
    ]
    if s.get("controller_options"):
        lines.append("tuning          " + ", ".join(f"{k} = {v}" for k, v in
                                                     s["controller_options"].items()))
    if s.get("calibration") or s.get("calibration_matches_plant") is False:
        cal = ", ".join(f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}"
                        for k, v in (s.get("calibration") or {}).items()) or "nominal car"
        plant = "" if s.get("calibration_matches_plant") else " (the plant differs)"
        lines.append(f"calibration     {cal}{plant}")
    if not s["stopped"]:
        lines.append(f"did not stop within {s['sim_time_s']:.1f} s of simulated time: still at "
                     f"{s['final_speed_mps'] * 3.6:.1f} km/h")
    if not s["valid"]:
        lines.append("scores            efficiency, mean decel. and adhesion utilisation are not "
                     "given: the run left the range where they mean something")
    mu_lo, mu_hi = s["road_peak_mu_min"], s["road_peak_mu_max"]
    mu = f"{mu_lo:.3f}" if abs(mu_hi - mu_lo) < 1e-9 else f"{mu_lo:.3f}..{mu_hi:.3f}"
    lines += [
        f"stopping time   {_f(s['stopping_time_s'])} s   (physical limit {_f(s['physical_limit_time_s'])} s"
        f" at demand {s['demand_g']:g} g, efficiency {_f(s['efficiency'], '{:.3f}')})",
        f"stopping dist.  {_f(s['stopping_distance_m'], '{:.1f}')} m   (physical limit "
        f"{_f(s['physical_limit_distance_m'], '{:.1f}')} m)",
        f"mean decel.     {_f(s['mean_decel_g'], '{:.3f}')} g   (road peak mu {mu} under the wheels)",
        "max slip >15km/h " + "  ".join(f"{w} {s['max_slip'][w]:.2f}" for w in WHEELS),
        "wheel locked    " + "  ".join(f"{w} {'yes' if s['wheel_locked'][w] else 'no'}" for w in WHEELS),
        f"yaw, drift      max |yaw| {s['max_abs_yaw_deg']:.1f} deg, max |yaw rate| "
        f"{s['max_abs_yaw_rate_deg_s']:.2f} deg/s, max lateral offset "
        f"{s['max_abs_lateral_offset_m']:.2f} m",
        f"simulation      {s['sim_time_s']:.2f} s in {s['steps']} steps, wall {s['wall_time_s']:.2f} s,"
        f" real-time factor {s['real_time_factor']:.1f}",
    ]
    if any(k.startswith("hil_") for k in s):
        lines += hil_lines(s)
    return "\n".join(lines)


def _hil_value(v) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return _f(v, "{:g}")
    return str(v)


def hil_lines(s: dict) -> list[str]:
    """The CAN link's counters (the ``hil_*`` summary keys), for a run with ``--hil``:
    every key is shown, the known ones in words."""
    shown = set()

    def g(key):
        shown.add(key)
        return _hil_value(s.get(key, "n/a"))

    lines = [
        f"CAN link        {g('hil_mode')}, {g('hil_cycle_ms')} ms cycle: {g('hil_cycles')} cycles, "
        f"{g('hil_status_ok')} status frames used, E2E {g('hil_e2e_state')}, authenticated "
        f"{g('hil_authenticated')}",
        f"CAN errors      missing {g('hil_missing')}, rejected {g('hil_rejected')}, timeouts "
        f"{g('hil_timeouts')}, E2E invalid {g('hil_e2e_invalid')}, restarts "
        f"{g('hil_restarts')}, floods {g('hil_floods')}, auth rejected {g('hil_auth_rejected')}",
        f"CAN fallback    {g('hil_fallback_cycles')} cycles, fault active at the end "
        f"{g('hil_fault_active')}",
    ]
    if s.get("hil_mode") == "realtime":
        lines.append(
            f"realtime        {g('hil_overruns')} overruns in {g('hil_paced_steps')} paced steps "
            f"(max {g('hil_overrun_max_us')} us late), step-start jitter p50 "
            f"{g('hil_jitter_p50_us')} us, p99 {g('hil_jitter_p99_us')} us, max "
            f"{g('hil_jitter_max_us')} us, resyncs {g('hil_resyncs')}")
    rest = [k for k in s if k.startswith("hil_") and k not in shown
            and not (s.get("hil_mode") != "realtime" and k in _REALTIME_ONLY)]
    if rest:
        lines.append("CAN other       " + ", ".join(f"{k[4:]} {_hil_value(s[k])}" for k in rest))
    return lines


# lockstep runs carry these as zeros (no pacing): not shown for them
_REALTIME_ONLY = frozenset({"hil_overruns", "hil_jitter_p99_us"})
