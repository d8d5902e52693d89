"""``mjcoop bench``: what one run costs, per controller, measured in one process.

For each controller (none, abs, coop), 100 km/h on mu = 0.5, 1 kHz physics:

* **real-time factor of the whole** ``run()``: simulated seconds over the wall time of
  the call (model build, set-up, loop, result and summary), and of the step loop alone
  (the summary's ``real_time_factor``);
* **per-step ratio**: the loop's wall time per physics step over a bare ``mj_step`` of
  the same model with the brakes on (the spin joints' friction loss at the pedal's
  pressure, so the constraint solver has its rows), no callback, no controller, 2,000
  steps per call (no Python between steps: the compiled loop has none either);
* **whole process**: the wall time of ``python -m mjcoop.cli brake --speed 100 --road
  mu=0.5 --controller C --json`` in a child process (interpreter start, imports, numba
  cache loads, run, exit), its numba cache warm.

The machine is shared and noisy, so every figure is the median of ``repeats``
repetitions interleaved across the controllers and the three kinds of measurement,
reported with its quartiles and range, and the load average before and after.
"""

from __future__ import annotations

import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import mujoco

from mjcoop.errors import InputError
from mjcoop.inputs.scenario import Scenario
from mjcoop.plant import model as model_mod
from mjcoop.sim.controller import pedal_pressure_pa
from mjcoop.sim.loop import RunOptions, run

CONTROLLERS = ("none", "abs", "coop")
ROOT = Path(__file__).resolve().parent.parent
SPEED_KMH = 100.0
ROAD = "mu=0.5"


def spread(xs: list[float]) -> dict:
    """``median``, quartiles ``q1``/``q3``, ``min``, ``max`` of the samples."""
    q = statistics.quantiles(xs, n=4, method="inclusive") if len(xs) > 1 else [xs[0]] * 3
    return {"median": statistics.median(xs), "q1": q[0], "q3": q[2], "min": min(xs),
            "max": max(xs), "n": len(xs)}


def _braked(car, sc: Scenario) -> None:
    """The spin joints' friction loss of full braking at the pedal's line pressure."""
    p = sc.vehicle
    line_pa = min(pedal_pressure_pa(sc.demand_decel_mps2, p, car.rolling_radius_m),
                  p.booster.max_pressure_pa)
    b = p.brake
    torque = [b.front.torque_per_pa * line_pa] * 2 \
        + [b.rear.torque_per_pa * line_pa * b.rear_pressure_ratio] * 2
    car.model.dof_frictionloss[car.spin_dofs] = torque


def _bare_step_us(car, steps: int) -> float:
    m = car.model
    d = mujoco.MjData(m)
    step = mujoco.mj_step
    total = 0.0
    chunk = 2000  # restart before the unsupported car has fallen far
    done = 0
    while done < steps:
        model_mod.initial_state(car, d, SPEED_KMH / 3.6)
        n = min(chunk, steps - done)
        t0 = time.perf_counter()
        step(m, d, n)  # n steps in one call: no Python per step (the loop has none either)
        total += time.perf_counter() - t0
        done += n
    return total / steps * 1e6


def _process_s(controller: str) -> float:
    """Wall time of one ``mjcoop brake --json`` process running this checkout's code."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    argv = [sys.executable, "-m", "mjcoop.cli", "brake", "--speed", f"{SPEED_KMH:g}",
            "--road", ROAD, "--controller", controller, "--json"]
    t0 = time.perf_counter()
    out = subprocess.run(argv, env=env, cwd=ROOT, capture_output=True, text=True, timeout=300)
    wall = time.perf_counter() - t0
    if out.returncode != 0:
        raise RuntimeError(f"`{' '.join(argv[2:])}` exited with {out.returncode}: "
                           f"{out.stderr.strip()[-300:]}")
    return wall


def _controllers(controller: str) -> tuple[str, ...]:
    if controller == "all":
        return CONTROLLERS
    if controller not in CONTROLLERS:
        raise InputError(f"--controller: unknown {controller!r}; allowed: "
                         f"{', '.join(CONTROLLERS)} or all")
    return (controller,)


def run_bench(controller: str = "all", bare_steps: int = 20000, rrd: bool = False,
              repeats: int = 7, process: bool = True, progress=None) -> dict:
    """The figures of the module docstring for ``controller`` (one name or ``all``),
    medians over ``repeats`` interleaved repetitions. ``process=False`` skips the
    whole-process timing. ``progress(done, total, label)`` is told of each measurement
    as it starts."""
    from mjcoop.rerun_bench import rrd_units  # lazy: rerun loads only when its cost is measured

    names = _controllers(controller)
    total = len(names) * (1 + repeats) + (len(names) * rrd_units(6 * repeats) if rrd else 0)
    done = [0]

    def step(label):
        if progress is not None:
            progress(done[0], total, label)
        done[0] += 1

    load0 = os.getloadavg()
    scen = {c: Scenario(speed_kmh=SPEED_KMH, road=ROAD, controller=c, name="bench")
            for c in names}
    car = model_mod.build(scen[names[0]].vehicle)
    _braked(car, scen[names[0]])
    for c in names:
        step(f"warm-up {c}")
        run(scen[c])  # compile or load the kernels, warm the caches
        if process:
            _process_s(c)  # and the child's numba cache
    if mujoco.get_mjcb_passive() is not None:
        raise RuntimeError("a MuJoCo passive callback is still installed")
    ideal_opts = RunOptions(ideal_actuators=True)
    raw = {c: {k: [] for k in ("bare", "loop", "run", "rtf_run", "rtf_loop", "ideal",
                               "process")} for c in names}
    steps = {}
    for i in range(repeats):
        k = i % len(names)
        for c in names[k:] + names[:k]:  # each controller first in turn
            step(f"{c} {i + 1}/{repeats}")
            r = raw[c]
            r["bare"].append(_bare_step_us(car, bare_steps))
            t0 = time.perf_counter()
            s = run(scen[c]).summary
            whole = time.perf_counter() - t0
            steps[c] = s["steps"]
            r["loop"].append(s["wall_time_s"] / s["steps"] * 1e6)
            r["run"].append(whole)
            r["rtf_run"].append(s["sim_time_s"] / whole)
            r["rtf_loop"].append(s["real_time_factor"])
            s = run(scen[c], ideal_opts).summary
            r["ideal"].append(s["wall_time_s"] / s["steps"] * 1e6)
            if process:
                r["process"].append(_process_s(c))
    per = {}
    for c in names:
        r = raw[c]
        per[c] = {
            "steps": steps[c],
            "bare_step_us": spread(r["bare"]),
            "loop_step_us": spread(r["loop"]),
            # each repetition's ratio, so that drift of the machine's speed cancels
            "step_ratio": spread([a / b for a, b in zip(r["loop"], r["bare"])]),
            "run_wall_s": spread(r["run"]),
            "real_time_factor_run": spread(r["rtf_run"]),
            "real_time_factor_loop": spread(r["rtf_loop"]),
            "ideal_actuators_step_us": spread(r["ideal"]),
            "blocks_overhead": spread([a / b - 1.0 for a, b in zip(r["loop"], r["ideal"])]),
        }
        if process:
            per[c]["process_wall_s"] = spread(r["process"])
    out = {
        "speed_kmh": SPEED_KMH,
        "road": ROAD,
        "timestep_s": car.timestep_s,
        "repeats": repeats,
        "controllers": per,
        "load_average_before": list(load0),
        "load_average_after": list(os.getloadavg()),
        "cpus": os.cpu_count(),
        "machine": f"{platform.machine()} {platform.processor() or ''} {_cpu_name()}".strip(),
        "python": platform.python_version(),
        "mujoco": mujoco.__version__,
    }
    if rrd:
        from mjcoop.rerun_bench import rrd_cost  # lazy: rerun loads only when its cost is measured

        # the shared machine's noise is large next to the effect: many pairs
        out["rrd"] = {c: rrd_cost(scen[c], repeats=6 * repeats,
                                  progress=lambda label, c=c: step(f"rrd {c}: {label}"))
                      for c in names}
    return out


def _cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return ""


def _ms(x: dict, scale: float = 1e3, fmt: str = "{:.0f}") -> str:
    f = fmt.format
    return f"{f(x['median'] * scale)} ({f(x['q1'] * scale)}..{f(x['q3'] * scale)})"


def format_bench(r: dict) -> str:
    la0 = " ".join(f"{x:.2f}" for x in r["load_average_before"])
    la1 = " ".join(f"{x:.2f}" for x in r["load_average_after"])
    lines = [
        f"machine          {r['machine']}, {r['cpus']} CPUs, Python {r['python']}, "
        f"MuJoCo {r['mujoco']}",
        f"load average     {la0} before, {la1} after",
        f"scenario         {r['speed_kmh']:g} km/h on {r['road']}, physics step "
        f"{r['timestep_s'] * 1e3:g} ms; medians of {r['repeats']} interleaved repetitions "
        f"(quartiles)",
        "",
        "| controller | real-time factor, whole run() | loop only | per step: loop / bare "
        "mj_step with brakes | ratio | `mjcoop brake --json` process |",
        "|---|---|---|---|---|---|",
    ]
    for c, p in r["controllers"].items():
        proc = _ms(p["process_wall_s"], 1.0, "{:.2f}") + " s" if "process_wall_s" in p else "-"
        lines.append(
            f"| {c} | {_ms(p['real_time_factor_run'], 1.0, '{:.1f}')} "
            f"| {_ms(p['real_time_factor_loop'], 1.0, '{:.1f}')} "
            f"| {p['loop_step_us']['median']:.2f} / {p['bare_step_us']['median']:.2f} us "
            f"| {_ms(p['step_ratio'], 1.0, '{:.2f}')} | {proc} |")
    lines.append("")
    for c, p in r["controllers"].items():
        lines.append(f"{c}: whole run() {_ms(p['run_wall_s'])} ms for {p['steps']} steps; "
                     f"the motor and booster blocks against ideal actuators: "
                     f"{_ms(p['blocks_overhead'], 100.0, '{:+.1f}')} %")
    for c, q in r.get("rrd", {}).items():
        q1, q3 = q["rrd_cost_iqr"]
        lines.append(f"rrd cost ({c}) {100 * q['rrd_cost']:.1f} % of run(): saving the finished "
                     f"result takes {q['rrd_save_s'] * 1e3:.0f} ms after a "
                     f"{q['rrd_run_s'] * 1e3:.0f} ms run (medians of {q['rrd_pairs']} pairs, "
                     f"quartiles {100 * q1:.1f} .. {100 * q3:.1f} %)")
        lines.append(f"                 {100 * q['cli_rrd_overhead']:.1f} % of the `mjcoop brake` "
                     f"command's wall time ({q['cli_wall_s']:.2f} s plain, "
                     f"{q['cli_rrd_wall_s']:.2f} s with --rrd)")
    return "\n".join(lines)
