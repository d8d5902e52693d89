"""HIL acceptance (issue 6): the loop over CAN against the same loop without it, a node in
another OS process, faults, logs and malformed frames.

References are independent of the code under test: the plain (non-HIL) run of the same
scenario, the published CRC-8/SAE-J1850 check value, cantools decoding the files that
python-can's LogReader reads back, the controller's own command trace. Every receive has
a timeout; the node process is always killed.
"""

from __future__ import annotations

import math
import time
import uuid

import can
import cantools
import numpy as np
import pytest

from hil import (
    CanBooster,
    FaultConfig,
    HilConfig,
    SocketcandHub,
    bench_realtime,
    crc8_sae_j1850,
    main_booster_node,
    make_can_booster,
    run_hil,
)
from hil.node import BoosterNode
from hil.protocol import DBC_PATH, Codec
from mjcoop.errors import InputError
from mjcoop.inputs.scenario import Scenario
from mjcoop.sim.controller import Commands, Controller, Sensors
from mjcoop.sim.loop import RunOptions, run

PAPER = Scenario(speed_kmh=100.0, road="mu=0.5", controller="none")
# Fault runs: 0.4 g on mu = 0.5 does not lock a wheel without ABS (the driver alone
# does not cause lock), so a locked wheel would be the fallback's doing.
FAULT_SC = Scenario(speed_kmh=100.0, road="mu=0.5", controller="none", demand_g=0.4)
CYCLE = 0.01


@pytest.fixture(scope="module")
def paper_plain():
    return run(PAPER)


@pytest.fixture(scope="module")
def paper_lockstep():
    return run_hil(PAPER, HilConfig())


@pytest.fixture(scope="module")
def fault_plain():
    return run(FAULT_SC)


# -- database and checksum ------------------------------------------------------------

def test_crc8_sae_j1850_check_value():
    assert crc8_sae_j1850(b"123456789") == 0x4B  # catalogue check value of CRC-8/SAE-J1850
    assert crc8_sae_j1850(b"") == 0x00


def test_dbc_messages_scaling_and_cycle_times():
    db = cantools.database.load_file(str(DBC_PATH))
    cmd = db.get_message_by_name("VCU_BoosterCmd")
    st = db.get_message_by_name("BST_Status")
    assert (cmd.frame_id, cmd.length, cmd.cycle_time) == (0x120, 8, 10)
    assert (st.frame_id, st.length, st.cycle_time) == (0x121, 8, 10)
    names = {s.name for s in cmd.signals}
    assert {"BstCmd_PressureReq", "BstCmd_Mode", "BstCmd_AliveCounter", "BstCmd_Checksum"} <= names
    names = {s.name for s in st.signals}
    assert {"BstSt_Pressure", "BstSt_State", "BstSt_AliveCounter", "BstSt_Checksum",
            "BstSt_FltCmdTimeout"} <= names
    data = Codec().encode_command(123.45e5, 1, 7)
    assert data[0] | data[1] << 8 == 12345  # 0.01 bar per bit, Intel byte order
    d = cmd.decode(data, decode_choices=False)
    assert d["BstCmd_PressureReq"] == pytest.approx(123.45)
    assert d["BstCmd_Mode"] == 1 and d["BstCmd_AliveCounter"] == 7
    head = bytes((0x20, 0x01))
    assert d["BstCmd_Checksum"] == crc8_sae_j1850(head + data[:7])
    with pytest.raises(cantools.database.EncodeError):
        cmd.encode({"BstCmd_PressureReq": 170.0, "BstCmd_Mode": 1, "BstCmd_AliveCounter": 0,
                    "BstCmd_Checksum": 0}, strict=True)


# -- lockstep against the plain loop ------------------------------------------------------

def test_lockstep_paper_test_matches_the_plain_run(paper_plain, paper_lockstep):
    res, rep = paper_lockstep
    t0 = paper_plain.summary["stopping_time_s"]
    t1 = res.summary["stopping_time_s"]
    print(f"\npaper test: stopping time {t0:.3f} s without HIL, {t1:.3f} s lockstep HIL "
          f"({100 * (t1 / t0 - 1):+.3f} %), {rep['cycles']} CAN cycles")
    assert res.summary["stopped"]
    assert t1 == pytest.approx(t0, rel=0.02)
    assert rep["status_ok"] == rep["cycles"] and not rep["counts"]
    assert res.summary["hil_cycles"] == rep["cycles"] and res.summary["hil_missing"] == 0


def test_lockstep_with_the_node_in_a_thread_waits_for_each_answer():
    sc = Scenario(speed_kmh=60.0, road="mu=0.5", controller="none", demand_g=0.4, max_time_s=1.0)
    ch = f"t-{uuid.uuid4()}"
    node_bus = can.Bus(interface="virtual", channel=ch)
    node = BoosterNode(node_bus, sc.vehicle.booster, mode="lockstep")
    node.start_thread()
    try:
        with CanBooster(interface="virtual", channel=ch, params=sc.vehicle.booster,
                        rx_timeout_s=2.0) as cb:
            res = run(sc, RunOptions(booster=cb))
            rep = cb.report()
    finally:
        node.stop()
        node_bus.shutdown()
    ref = run_hil(sc, HilConfig())[0]
    assert rep["status_ok"] == rep["cycles"] > 90
    np.testing.assert_allclose(res.traces["booster_pressure_pa"],
                               ref.traces["booster_pressure_pa"], atol=1.0)


def test_node_in_a_separate_process_matches_the_in_process_run(paper_lockstep):
    ref, _ = paper_lockstep
    t = time.perf_counter()
    cb = make_can_booster(PAPER, HilConfig(node="process"))
    proc = cb.node_process
    try:
        assert proc.pid != 0
        res = run(PAPER, RunOptions(booster=cb))
        rep = cb.report()
    finally:
        cb.close()
    assert proc.proc.poll() is not None, "the node process must be gone"
    t0 = ref.summary["stopping_time_s"]
    t1 = res.summary["stopping_time_s"]
    dp = np.max(np.abs(res.traces["booster_pressure_pa"] - ref.traces["booster_pressure_pa"]))
    print(f"\ncross-process (socketcand over 127.0.0.1, node pid {proc.pid}): stopping time "
          f"{t1:.3f} s vs {t0:.3f} s in-process, max pressure difference {dp:.3g} Pa, "
          f"{rep['cycles']} cycles, {time.perf_counter() - t:.1f} s wall")
    assert t1 == pytest.approx(t0, rel=0.02)
    assert rep["status_ok"] == rep["cycles"]


class _KillNodeAt(Controller):
    """The ``none`` controller that kills the node process at ``t_kill``."""

    name = "none"
    period_s = 0.01

    def __init__(self, proc, t_kill):
        super().__init__()
        self.proc, self.t_kill = proc, t_kill

    def step(self, t_s, sensors, cmd):
        if t_s >= self.t_kill and self.proc.poll() is None:
            self.proc.kill()
        cmd.booster_pressure_cmd_pa = sensors.pedal_pressure_pa
        cmd.caliper_pressure_pa[:] = np.nan
        cmd.motor_torque_cmd_nm[:] = 0.0


def test_a_node_process_that_dies_mid_run_is_survived():
    sc = Scenario(speed_kmh=100.0, road="mu=0.5", controller="none", demand_g=0.4,
                  max_time_s=1.5)
    t = time.perf_counter()
    with make_can_booster(sc, HilConfig(node="process", rx_timeout_s=0.3)) as cb:
        res = run(sc, RunOptions(booster=cb, controller=_KillNodeAt(cb.node_process.proc, 0.5)))
        rep = cb.report()
    wall = time.perf_counter() - t
    p = res.traces["booster_pressure_pa"]
    assert rep["counts"]["timeout"] == 1 and cb.fault_active
    assert np.all(np.isfinite(p)) and p.max() <= 160e5
    k = np.searchsorted(res.time_s, 1.4)
    assert p[k] == pytest.approx(res.traces["booster_pressure_cmd_pa"][k], rel=0.05)  # model
    print(f"\nnode process killed at 0.5 s: timeout, fallback for {rep['fallback_cycles']} "
          f"cycles, run {wall:.1f} s wall")
    assert wall < 30.0


# -- faults ---------------------------------------------------------------------------

FAULTS = {
    # name: (FaultConfig, detecting event, within cycles)
    "drop": (FaultConfig(drop_rate=0.3, start_s=0.5, end_s=3.0), "missing", 1),
    "delay": (FaultConfig(delay_s=0.03, start_s=1.0, end_s=1.5), "missing", 1),
    "corrupt": (FaultConfig(corrupt_rate=0.3, start_s=1.0, end_s=2.0), "bad_checksum", 1),
    "alive_frozen": (FaultConfig(freeze_alive_at_s=1.0, freeze_for_s=0.5), "alive_frozen", 1),
    "silent": (FaultConfig(silent_at_s=1.0), "timeout", 3),
    "restart": (FaultConfig(restart_at_s=1.0, restart_boot_s=0.05), "restart", 6),
    "babble": (FaultConfig(babble_rate=0.5), "foreign_id", 1),
}


@pytest.mark.parametrize("fault", list(FAULTS))
def test_fault_is_detected_counted_and_the_car_stops_without_lock(fault, fault_plain):
    cfg, event, within = FAULTS[fault]
    res, rep = run_hil(FAULT_SC, HilConfig(faults=cfg))
    s = res.summary
    injected = rep["node"]["injected_counts"].get(fault, 0)
    lat = rep["detection_latency_cycles"][fault]
    print(f"\n{fault}: injected {injected}, detected {rep['counts']}, latency {lat}, "
          f"fallback {rep['fallback_cycles']} cycles, stop {s['stopping_time_s']:.3f} s "
          f"(no fault {fault_plain.summary['stopping_time_s']:.3f} s)")
    assert injected > 0
    assert rep["counts"].get(event, 0) > 0
    assert lat[event] <= within
    assert s["stopped"]
    assert not any(s["wheel_locked"].values())
    p = res.traces["booster_pressure_pa"]
    assert np.all(np.isfinite(p)) and p.min() >= 0.0 and p.max() <= 160e5
    assert rep["last_exception"] is None
    if fault in ("silent", "restart", "alive_frozen", "delay"):
        # silent, restart, delay: a timeout; alive_frozen: the E2E window (a repeated
        # counter is an error) goes INVALID before the timeout would
        assert rep["counts"]["fallback"] >= 1 and rep["fallback_cycles"] > 0
    if fault == "silent":
        assert s["hil_fault_active"]
    if fault in ("restart", "alive_frozen", "delay"):
        assert rep["counts"]["recovered"] >= 1 and not s["hil_fault_active"]


def test_release_fallback_ramps_down_and_recovers():
    cfg = FaultConfig(silent_at_s=1.0, silent_for_s=0.3)
    res, rep = run_hil(FAULT_SC, HilConfig(faults=cfg, fallback="release"))
    t = res.time_s
    p = res.traces["booster_pressure_pa"]
    held = p[np.searchsorted(t, 1.0)]
    # after the timeout (3 cycles) the pressure falls at <= 100 bar/s
    k = np.searchsorted(t, 1.25)
    assert p[k] < held - 10e5
    assert np.all(np.diff(p[np.searchsorted(t, 1.04):k]) <= 1e7 * 0.005 + 1.0)
    assert rep["counts"]["timeout"] == 1 and rep["counts"]["recovered"] == 1
    assert res.summary["stopped"] and not any(res.summary["wheel_locked"].values())


# -- logs -----------------------------------------------------------------------------

class SinePressure(Controller):
    """Varying booster command (to make the log comparison meaningful)."""

    name = "sine"
    period_s = 0.01

    def step(self, t_s: float, sensors: Sensors, cmd: Commands) -> None:
        cmd.booster_pressure_cmd_pa = 30e5 + 20e5 * math.sin(2 * math.pi * 2.0 * t_s)
        cmd.caliper_pressure_pa[:] = np.nan
        cmd.motor_torque_cmd_nm[:] = 0.0


def test_can_log_reads_back_and_matches_the_command_trace(tmp_path):
    sc = Scenario(speed_kmh=100.0, road="dry_asphalt", controller="none", max_time_s=1.5)
    blf, asc = tmp_path / "run.blf", tmp_path / "run.asc"
    res, rep = run_hil(sc, HilConfig(log=(str(blf), str(asc))),
                       RunOptions(controller=SinePressure()))
    db = cantools.database.load_file(str(DBC_PATH))
    cmd_def = db.get_message_by_name("VCU_BoosterCmd")
    t = res.time_s
    trace = res.traces["booster_pressure_cmd_pa"]
    for path in (blf, asc):
        with can.LogReader(str(path)) as reader:
            msgs = list(reader)
        cmds = [m for m in msgs if m.arbitration_id == cmd_def.frame_id]
        status = [m for m in msgs if m.arbitration_id == 0x121]
        assert all(not m.is_rx for m in cmds) and all(m.is_rx for m in status)
        dec = [cmd_def.decode(bytes(m.data), decode_choices=False) for m in cmds]
        assert dec[0]["BstCmd_Mode"] == 2  # the reset handshake
        run_cmds = dec[1:]
        assert len(run_cmds) == rep["cycles"]
        p_log = np.array([d["BstCmd_PressureReq"] for d in run_cmds]) * 1e5
        idx = np.searchsorted(t, np.arange(len(p_log)) * CYCLE - 1e-9)
        ref = np.clip(trace[idx], 0.0, 160e5)
        assert np.ptp(ref) > 30e5
        # cycle 0 is skipped: the trace row at t = 0 is recorded by the initial forward
        # pass, before the loop's first block update, and shows no command yet
        np.testing.assert_allclose(p_log[1:], ref[1:], atol=500.0 + 1e-6)  # half an LSB
        # timestamps follow the cycle (lockstep logs carry simulated time)
        ts = np.array([m.timestamp for m in cmds[1:]])
        np.testing.assert_allclose(np.diff(ts), CYCLE, atol=2e-4)
        for m in status:
            db.get_message_by_frame_id(m.arbitration_id).decode(bytes(m.data))
        assert len(status) == rep["cycles"] + 1


# -- malformed frames and errors ----------------------------------------------------------

def test_malformed_frames_are_rejected_and_counted():
    ch = f"t-{uuid.uuid4()}"
    node_bus = can.Bus(interface="virtual", channel=ch)
    rogue = can.Bus(interface="virtual", channel=ch)
    codec = Codec()
    node = BoosterNode(node_bus, noise_std_pa=0.0)
    try:
        with CanBooster(interface="virtual", channel=ch, node=node) as cb:
            cb.reset()
            for _ in range(20):
                cb.step(50e5)
            good = codec.encode_status(12e5, 2, 0, 0)
            bad_crc = codec.status.encode({**codec.status.decode(good, decode_choices=False),
                                           "BstSt_Checksum": 0x00 if good[7] else 0x01})
            junk = [
                can.Message(arbitration_id=0x7A0, is_extended_id=False, data=good),
                can.Message(arbitration_id=0x121, is_extended_id=True, data=good),
                can.Message(arbitration_id=0x121, is_extended_id=False, data=good[:6]),
                can.Message(arbitration_id=0x121, is_extended_id=False, data=bad_crc),
                can.Message(arbitration_id=0x121, is_extended_id=False, is_error_frame=True),
                can.Message(arbitration_id=0x120, is_extended_id=False, data=bytes(8)),
            ]
            for m in junk:
                rogue.send(m)
            outs = [cb.step(50e5) for _ in range(20)]
            rep = cb.report()
    finally:
        rogue.shutdown()
        node_bus.shutdown()
    c = rep["counts"]
    assert c["foreign_id"] >= 3  # 0x7A0, the extended 0x121, and the rogue command frame
    assert c["bad_length"] == 1 and c["bad_checksum"] == 1 and c["error_frame"] == 1
    # the cycle that held the bad frames delivers no status (E2E: a cycle with an error is
    # not used); one error in the window is tolerated: no fallback
    assert c["missing"] == 1 and "timeout" not in c and "fallback" not in c
    assert node.rx_counts["bad_checksum"] >= 1  # the node refused the rogue command
    assert all(math.isfinite(p) and 0.0 <= p <= 160e5 for p in outs)
    assert outs[-1] == pytest.approx(50e5, rel=0.03)  # the step response (1.5 % overshoot)


class _BrokenBus:
    channel_info = "broken"

    def send(self, msg, timeout=None):
        raise can.CanOperationError("bus off")

    def recv(self, timeout=None):
        raise OSError("interface went down")

    def shutdown(self):
        pass


def test_no_exception_escapes_and_the_pressure_stays_safe():
    cb = CanBooster(_BrokenBus(), require_node=False)
    cb.reset()
    outs = [cb.step(v) for v in [40e5] * 50 + [math.nan, float("inf"), -5.0, "x"] + [40e5] * 10]
    rep = cb.report()
    assert all(math.isfinite(p) and 0.0 <= p <= 160e5 for p in outs)
    assert rep["counts"]["tx_error"] > 0 and rep["counts"]["nan_command"] == 2
    assert cb.fault_active
    with pytest.raises(InputError, match="no booster answered"):
        CanBooster(_BrokenBus(), reset_timeout_s=0.1).reset()


def test_bad_options_are_refused():
    with pytest.raises(InputError, match="hil.faults.drop_rate"):
        FaultConfig.from_dict({"drop_rate": 2.0})
    with pytest.raises(InputError, match="unknown key"):
        HilConfig.from_dict({"cycle": 10})
    with pytest.raises(InputError, match="whole multiple"):
        CanBooster(can.Bus(interface="virtual", channel=f"t-{uuid.uuid4()}"), cycle_s=0.0075)
    with pytest.raises(InputError, match="loopback"):
        SocketcandHub(host="10.0.0.1")
    assert main_booster_node(["--interface", "no_such_interface"]) == 2
    cfg = HilConfig.from_dict({"mode": "realtime", "cycle_ms": 5, "log": "x.blf",
                               "faults": {"drop_rate": 0.1, "silent_for_s": None}})
    assert cfg.cycle_ms == 5 and cfg.faults.drop_rate == 0.1 and cfg.log == ("x.blf",)


# -- realtime ---------------------------------------------------------------------------

def _realtime_ok(r) -> bool:
    return (0.9 <= r["wall_time_s"] / r["sim_time_s"] <= 1.3 and r["hil_steps"] >= 200
            and r["hil_status_ok"] >= 0.8 * r["hil_cycles"])


def test_realtime_run_is_paced_and_reports_jitter():
    """Wall time within 0.9-1.3 x simulated time and at least 80 % of the cycles with a
    valid status frame. The node runs in a thread that shares the interpreter with the
    physics, so on a loaded machine (CI on 2 cores, another process taking one) a single
    1 s run can lose a burst of cycles to the scheduler; the bound must hold in one of
    three runs, and every run's accounting must add up."""
    tries = []
    for _ in range(3):
        r = bench_realtime(1.0)
        tries.append(r)
        print(f"\nrealtime 1 s (node thread): overruns {r['hil_overruns']}/{r['hil_steps']}, "
              f"jitter p50 {r['hil_jitter_p50_us']:.0f} us p99 {r['hil_jitter_p99_us']:.0f} us "
              f"max {r['hil_jitter_max_us']:.0f} us, status {r['hil_status_ok']}/{r['hil_cycles']}, "
              f"missing {r['hil_missing']}, RTF {r['real_time_factor']:.3f}")
        assert r["hil_status_ok"] + r["hil_missing"] == r["hil_cycles"]
        if _realtime_ok(r):
            break
    assert _realtime_ok(tries[-1]), f"no run of three met the realtime bounds: {tries}"
    for k in ("hil_overruns", "hil_jitter_p99_us", "hil_jitter_max_us"):
        assert k in tries[-1]
