"""HIL link (issue 17): the AUTOSAR-style E2E receiver against attacks, the SecOC-style
authentication, the hub and its client, and the controllers' fallback when the booster
is lost.

References are independent of the code under test: the AUTOSAR E2E transition rules as
written in docs/hil.md (hand-evaluated sequences), the attack-free run of the same
scenario (lockstep is deterministic), RFC 2104 HMAC-SHA256 from ``hashlib`` directly,
and the motors' analytic deceleration limit (torque and power) for the stop without a
booster. Every run is lockstep on a private virtual channel unless stated; every
receive has a timeout; every thread and process is stopped in a ``finally``.
"""

from __future__ import annotations

import hashlib
import logging
import socket
import time
import uuid

import can
import numpy as np
import pytest

from hil import (
    CanBooster,
    E2EConfig,
    E2EStateMachine,
    FaultConfig,
    HilConfig,
    HilConnectError,
    SocketcandBus,
    SocketcandHub,
    load_key,
    run_hil,
    write_new_key,
)
from hil import e2e as E
from hil.attacks import CommandSpoofer, Duplicator, Flooder, Spoofer
from hil.node import BoosterNode
from hil.runner import NodeProcess, node_argv
from mjcoop.errors import InputError
from mjcoop.inputs.scenario import Scenario
from mjcoop.sim.loop import RunOptions, run

FAULT_SC = Scenario(speed_kmh=100.0, road="mu=0.5", controller="none", demand_g=0.4)
CYCLE_S = 0.01
ATTACK_CYCLE = 200  # attacks start at 2.0 s, with the car braking steadily
DETECT_CYCLES = 2   # E2EConfig defaults: the second error cycle in the window (1 = the first)


# -- the state machine and the counter check against the stated rules -----------------

OK, REP, WSQ, ERR, NND = E.OK, E.REPEATED, E.WRONGSEQUENCE, E.ERROR, E.NONEWDATA
V, I, N = E.VALID, E.INVALID, E.INIT


@pytest.mark.parametrize("seq, states", [
    # one error in the window is tolerated (MaxErrorStateValid = 1) ...
    ([OK, ERR, OK, OK], [V, V, V, V]),
    # ... a second within 10 cycles is not
    ([OK, ERR, OK, REP], [V, V, V, I]),
    ([OK, WSQ] + [OK] * 8 + [ERR], [V] * 10 + [I]),
    # errors 10 cycles apart: the first has left the window
    ([OK, ERR] + [OK] * 9 + [ERR], [V] * 12),
    # timeout: 3 cycles in a row without usable data (NONEWDATA is no error)
    ([OK, NND, NND, NND], [V, V, V, I]),
    ([OK, NND, NND, OK, NND, NND, OK], [V] * 7),
    # recovery: 3 OK in a row and an error-free window
    ([OK, NND, NND, NND, OK, OK, OK], [V, V, V, I, I, I, V]),
    # ... the window is clean only 10 cycles after the last error
    ([OK, ERR, ERR] + [OK] * 10, [V, V, I] + [I] * 9 + [V]),
    # INIT: the first error makes INVALID (MaxErrorStateInit = 0), an OK makes VALID
    ([ERR], [I]),
    ([OK], [V]),
])
def test_state_machine_follows_the_stated_autosar_rules(seq, states):
    sm = E2EStateMachine(E2EConfig())
    sm.reset(E.INIT)
    got = [sm.update(s, s == OK) for s in seq]
    assert [E.STATE_NAMES[s] for s in got] == [E.STATE_NAMES[s] for s in states]


@pytest.mark.parametrize("last, new, status, lost", [
    (5, 6, OK, 0), (15, 0, OK, 0), (5, 7, OK, 1), (5, 8, OK, 2),     # MaxDeltaCounter 3
    (5, 9, WSQ, 0), (5, 4, WSQ, 0), (5, 5, REP, 0), (14, 1, OK, 2),
])
def test_counter_check_delta_table(last, new, status, lost):
    c = E.CounterCheck(3)
    c.check(last)
    assert c.check(new) == (status, lost)


def test_interleaved_counter_sequences_always_collide():
    """Two senders' counters alternating (any offset): at most one of each pair of steps
    lies in 1..MaxDeltaCounter, for every allowed MaxDeltaCounter (1..8)."""
    for max_delta in range(1, 9):
        for off in range(16):
            c = E.CounterCheck(max_delta)
            c.check(0)
            bad = 0
            for k in range(1, 33):
                s1, _ = c.check((k + off) % 16)      # the other sender
                s2, _ = c.check(k % 16)              # the genuine one
                bad += (s1 != OK) + (s2 != OK)
            assert bad >= 32, (max_delta, off)


def test_e2e_settings_are_checked():
    with pytest.raises(InputError, match="max_delta_counter"):
        E2EConfig(max_delta_counter=9).validate()
    with pytest.raises(InputError, match="max_errors_valid"):
        E2EConfig(window_cycles=4, max_errors_valid=4).validate()
    with pytest.raises(InputError, match="e2e_window_cycles|window_cycles"):
        HilConfig.from_dict({"e2e_window_cycles": 0})


# -- attacks on a lockstep run -----------------------------------------------------------

class _Bench:
    """The genuine node plus attackers on one private virtual channel; the CanBooster
    drives them in turn after each command (deterministic). Attackers read but ignore
    the bus until the command of ``start_cycle``."""

    def __init__(self, sc, attackers=(), *, start_cycle=ATTACK_CYCLE, attackers_first=False,
                 key=None, node_key="same"):
        self.ch = f"e2e-{uuid.uuid4()}"
        self.buses = [can.Bus(interface="virtual", channel=self.ch)]
        self.node = BoosterNode(self.buses[0], sc.vehicle.booster,
                                key=key if node_key == "same" else node_key)
        self.attackers = []
        for make in attackers:
            b = can.Bus(interface="virtual", channel=self.ch)
            self.buses.append(b)
            a = make(b)
            a.active = False
            self.attackers.append(a)
        self.start_cycle = start_cycle
        self.first = attackers_first
        self.calls = 0
        self.extra = None
        sim = can.Bus(interface="virtual", channel=self.ch)
        self.buses.append(sim)
        self.cb = CanBooster(sim, node=self, params=sc.vehicle.booster,
                             period_s=sc.vehicle.sim.actuator_period_s, key=key)

    def service(self, timeout=0.0):
        cycle = self.calls - 1  # call 0 is the reset handshake
        self.calls += 1
        on = cycle >= self.start_cycle
        for a in self.attackers:
            a.active = on
        parts = self.attackers + [self.node] if self.first else [self.node] + self.attackers
        for p in parts:
            p.service(0.0)
        if on and self.extra is not None:
            self.extra(cycle)

    def report(self):
        return self.node.report()

    def run(self, sc):
        try:
            res = run(sc, RunOptions(booster=self.cb))
            return res, self.cb.report()
        finally:
            self.cb.close()
            for b in self.buses:
                b.shutdown()


@pytest.fixture(scope="module")
def clean():
    """The attack-free lockstep run: the reference of every attack below."""
    return _Bench(FAULT_SC).run(FAULT_SC)


def _detected(rep, start=ATTACK_CYCLE):
    """Cycles from the first attacked cycle to the fallback (1 = that very cycle)."""
    return rep["first_detected_cycle"]["fallback"] - start + 1


def _check_stop_and_pressure(res, clean_res, what):
    s, s0 = res.summary, clean_res.summary
    t, p = res.time_s, res.traces["booster_pressure_pa"]
    p0 = clean_res.traces["booster_pressure_pa"]
    k = np.searchsorted(t, ATTACK_CYCLE * CYCLE_S - 1e-9)
    n = min(len(p), len(p0))
    np.testing.assert_array_equal(p[:k], p0[:k])  # nothing changed before the attack
    dp = np.max(np.abs(p[k:n] - p0[k:n]))
    print(f"\n{what}: stop {s['stopping_time_s']:.3f} s (no attack {s0['stopping_time_s']:.3f} "
          f"s), max pressure difference after the attack {dp / 1e5:.3f} bar, "
          f"fault_active {s['hil_fault_active']}, e2e {s['hil_e2e_state']}")
    # the fallback model stands in for the measured pressure: the sensor's noise and
    # half a CAN cycle of timing apart, never the 0 or 160 bar a spoofer claims
    assert dp < 2e5
    assert s["stopped"] and not any(s["wheel_locked"].values())
    assert s["stopping_time_s"] == pytest.approx(s0["stopping_time_s"], rel=0.02)


SPOOFS = {
    "spoof 0 bar, own counter": lambda b: Spoofer(b, 0.0),
    "spoof 160 bar, own counter": lambda b: Spoofer(b, 160e5),
    "spoof 0 bar, genuine counter + 1": lambda b: Spoofer(b, 0.0, mirror=True),
    "spoof 160 bar, genuine counter + 1": lambda b: Spoofer(b, 160e5, mirror=True),
}


@pytest.mark.parametrize("first", [True, False], ids=["spoofer first", "node first"])
@pytest.mark.parametrize("name", list(SPOOFS))
def test_spoofer_is_detected_and_the_car_stops_with_the_fallback(name, first, clean):
    res, rep = _Bench(FAULT_SC, [SPOOFS[name]], attackers_first=first).run(FAULT_SC)
    lat = _detected(rep)
    print(f"\n{name} ({'first' if first else 'second'}): fallback {lat} cycles after the "
          f"first spoofed frame; counts {rep['counts']}")
    assert lat <= DETECT_CYCLES
    assert res.summary["hil_fault_active"] and res.summary["hil_e2e_state"] == "INVALID"
    _check_stop_and_pressure(res, clean[0], name)


def test_duplicated_stream_is_detected_and_the_car_stops(clean):
    res, rep = _Bench(FAULT_SC, [Duplicator]).run(FAULT_SC)
    lat = _detected(rep)
    print(f"\nduplicated stream: fallback {lat} cycles after the first duplicate; "
          f"counts {rep['counts']}")
    assert lat <= DETECT_CYCLES and rep["counts"]["alive_frozen"] > 0
    _check_stop_and_pressure(res, clean[0], "duplicated stream")


def test_junk_flood_over_the_bus_is_a_fault_not_a_slow_down(clean):
    """100 random 8-byte payloads under 0x121 per command, sent through the virtual bus
    from cycle 200 to the stop (about 50,000 frames)."""
    res, rep = _Bench(FAULT_SC, [lambda b: Flooder(b, 100, seed=3)]).run(FAULT_SC)
    lat = _detected(rep)
    print(f"\nflood over the bus: {rep['frames_received']} frames received, fallback {lat} "
          f"cycles after it began, counts {rep['counts']}")
    assert rep["frames_received"] > 40_000
    assert lat <= DETECT_CYCLES
    assert rep["counts"].get("restart", 0) == 0  # no false restarts from junk
    _check_stop_and_pressure(res, clean[0], "flood over the bus")


def test_one_million_junk_frames_at_the_receiver(clean):
    """1,000,000 random frames under 0x121 (2,000 a cycle, cycles 200 to 699) handed to
    the receiver's Listener callback, the function a python-can Notifier calls for each
    received frame (skipping only the virtual bus' per-frame deep copy)."""
    bench = _Bench(FAULT_SC)
    rng = np.random.default_rng(7)
    on_msg = bench.cb.listener.on_message_received
    sent = [0]

    def junk(cycle):
        if cycle >= ATTACK_CYCLE + 500:
            return
        data = rng.integers(0, 256, size=(2000, 8), dtype=np.uint8)
        for row in data:
            on_msg(can.Message(arbitration_id=0x121, is_extended_id=False,
                               data=row.tobytes(), check=False))
        sent[0] += len(data)

    bench.extra = junk
    t = time.perf_counter()
    res, rep = bench.run(FAULT_SC)
    wall = time.perf_counter() - t
    lat = _detected(rep)
    print(f"\n1 M junk frames: {sent[0]} sent, {rep['frames_received']} received, "
          f"{rep['frames_dropped_unread']} dropped unread, fallback {lat} cycles after the "
          f"flood began, {rep['counts'].get('flood', 0)} flood cycles, restarts "
          f"{rep['counts'].get('restart', 0)}, run {wall:.1f} s wall")
    assert sent[0] == 1_000_000
    assert lat <= DETECT_CYCLES
    assert rep["counts"]["flood"] >= 490
    assert rep["counts"].get("restart", 0) == 0
    _check_stop_and_pressure(res, clean[0], "1 M junk frames")


def test_the_link_recovers_once_a_flood_stops():
    bench = _Bench(FAULT_SC)
    on_msg = bench.cb.listener.on_message_received
    rng = np.random.default_rng(1)

    def junk(cycle):
        if cycle < ATTACK_CYCLE + 20:
            for row in rng.integers(0, 256, size=(300, 8), dtype=np.uint8):
                on_msg(can.Message(arbitration_id=0x121, is_extended_id=False,
                                   data=row.tobytes(), check=False))

    bench.extra = junk
    res, rep = bench.run(FAULT_SC)
    rec = rep["first_detected_cycle"]["recovered"] - (ATTACK_CYCLE + 20) + 1
    print(f"\nflood of 20 cycles: recovered in the {rec}th cycle after it")
    # recovery: an error-free window (10 cycles) and 3 OK cycles in a row
    assert 10 <= rec <= 12
    assert not res.summary["hil_fault_active"] and res.summary["stopped"]


# -- authentication ------------------------------------------------------------------------

@pytest.fixture
def key_file(tmp_path):
    p = tmp_path / "hil.key"
    write_new_key(p)
    return p


def test_mac_is_hmac_sha256_truncated_as_documented(key_file):
    from hil.secoc import Authenticator

    key = load_key(key_file)
    a = Authenticator(key)
    data = bytes(range(8))
    fv, mac = a.sign(0x121, data)
    ref = hashlib.new("sha256")  # RFC 2104 by hand: H((K ^ opad) || H((K ^ ipad) || m))
    k = key.ljust(64, b"\0")
    inner = hashlib.sha256(bytes(x ^ 0x36 for x in k) + b"\x01\x21" + data
                           + fv.to_bytes(4, "big")).digest()
    ref.update(bytes(x ^ 0x5C for x in k) + inner)
    assert mac == int.from_bytes(ref.digest()[:4], "big")


def test_key_files_are_checked(tmp_path):
    bad = tmp_path / "k"
    bad.write_text("zz")
    with pytest.raises(InputError, match="hexadecimal"):
        load_key(bad)
    bad.write_text("00" * 8)
    with pytest.raises(InputError, match="16 to 64"):
        load_key(bad)
    with pytest.raises(InputError, match="cannot read"):
        load_key(tmp_path / "missing")
    with pytest.raises(InputError, match="cannot read"):
        run_hil(FAULT_SC, HilConfig(key_file=str(tmp_path / "missing")))


@pytest.fixture(scope="module")
def clean_authenticated(tmp_path_factory):
    p = tmp_path_factory.mktemp("k") / "hil.key"
    key = write_new_key(p)
    return key, _Bench(FAULT_SC, key=key).run(FAULT_SC)


@pytest.mark.parametrize("name, make", [
    ("spoof 0 bar", lambda b: Spoofer(b, 0.0, mirror=True)),
    ("spoof 160 bar", lambda b: Spoofer(b, 160e5, mirror=True)),
    ("duplicated stream", Duplicator),
])
def test_with_authentication_frames_without_the_key_never_change_the_pressure(
        name, make, clean_authenticated, clean):
    key, (res0, _) = clean_authenticated
    # the authenticated run itself is the unauthenticated one, frame for frame
    np.testing.assert_array_equal(res0.traces["booster_pressure_pa"],
                                  clean[0].traces["booster_pressure_pa"])
    res, rep = _Bench(FAULT_SC, [make], attackers_first=True, key=key).run(FAULT_SC)
    rejected = rep["counts"].get("auth_fail", 0) + rep["counts"].get("stale", 0)
    print(f"\nauthenticated, {name}: {rejected} frames rejected, counts {rep['counts']}")
    assert rejected >= res.summary["hil_cycles"] - ATTACK_CYCLE - 2
    np.testing.assert_array_equal(res.traces["booster_pressure_pa"],
                                  res0.traces["booster_pressure_pa"])
    assert not res.summary["hil_fault_active"]


def test_with_authentication_a_node_ignores_commands_without_the_key(key_file):
    """The other direction: a keyless sender's commands for 160 bar (correct CRC, the
    genuine counter + 1). Without a key they move the booster; with it they do not."""
    key = load_key(key_file)
    sc = Scenario(speed_kmh=60.0, road="mu=0.5", controller="none", demand_g=0.2,
                  max_time_s=3.0)

    def node_pressure(k):
        bench = _Bench(sc, [lambda b: CommandSpoofer(b, 160e5)], attackers_first=False,
                       key=k, start_cycle=50)
        seen = []
        node = bench.node
        inner = node.cycle

        def spy():
            inner()
            seen.append(node.p_true)
        node.cycle = spy
        res, rep = bench.run(sc)
        return np.array(seen), rep

    p_plain, _ = node_pressure(None)
    p_auth, rep = node_pressure(key)
    print(f"\ncommand spoofer: node pressure max {p_plain.max() / 1e5:.1f} bar without a key, "
          f"{p_auth.max() / 1e5:.1f} bar with; node rejected {rep['node']['rx']['auth_fail']}")
    assert p_plain.max() > 100e5  # the control: the attack works without a key
    assert p_auth.max() < 0.5 * 160e5 and rep["node"]["rx"]["auth_fail"] > 50


def test_a_wrong_key_finds_no_booster(tmp_path):
    k1, k2 = tmp_path / "a", tmp_path / "b"
    sc = Scenario(speed_kmh=60.0, road="mu=0.5", controller="none", max_time_s=0.5)
    bench = _Bench(sc, key=write_new_key(k1), node_key=write_new_key(k2))
    try:
        with pytest.raises(HilConnectError, match="same key"):
            bench.cb.reset()
    finally:
        bench.cb.close()
        for b in bench.buses:
            b.shutdown()


def test_authenticated_node_in_another_process(key_file):
    sc = Scenario(speed_kmh=60.0, road="mu=0.5", controller="none", demand_g=0.4,
                  max_time_s=2.0)
    ref = run_hil(sc, HilConfig())[0]
    res, rep = run_hil(sc, HilConfig(node="process", key_file=str(key_file)))
    assert rep["status_ok"] == rep["cycles"] and rep["authenticated"]
    np.testing.assert_allclose(res.traces["booster_pressure_pa"],
                               ref.traces["booster_pressure_pa"], atol=1.0)


# -- a spoofer in a second process, over the hub -------------------------------------------

def test_spoofer_in_a_second_process_is_detected():
    sc = Scenario(speed_kmh=100.0, road="mu=0.5", controller="none", demand_g=0.4,
                  max_time_s=12.0)
    cfg = HilConfig(node="process")
    with SocketcandHub() as hub:
        kw = hub.bus_kwargs()
        node = NodeProcess(node_argv(cfg, interface="socketcand", channel="can0",
                                     bus_kwargs=kw, node_mode="lockstep",
                                     booster_params=sc.vehicle.booster))
        spoofer = None
        try:
            bus = SocketcandBus("can0", **kw)
            with CanBooster(bus, params=sc.vehicle.booster, rx_timeout_s=0.5,
                            reset_timeout_s=10.0) as cb:
                cb.add_closer(bus.shutdown)
                cb.reset()
                spoofer = NodeProcess.__new__(NodeProcess)
                _start_attack(spoofer, ["spoof", "--interface", "socketcand", "--channel",
                                        "can0", "--bus-arg", f"host={kw['host']}",
                                        "--bus-arg", f"port={kw['port']}",
                                        "--pressure-bar", "0", "--mirror"])
                res = run(sc, RunOptions(booster=_NoReset(cb)))
                rep = cb.report()
        finally:
            if spoofer is not None:
                spoofer.close()
            node.close()
    s = res.summary
    print(f"\nspoofer process: fallback at cycle {rep['first_detected_cycle'].get('fallback')}, "
          f"counts {rep['counts']}, stop {s['stopping_time_s']:.3f} s")
    assert rep["counts"]["fallback"] >= 1 and s["hil_fault_active"]
    assert s["stopped"] and s["stopping_time_s"] < 8.0


class _NoReset:
    """The CanBooster, already reset (so that the spoofer could join after the
    handshake): the loop's reset() is skipped once."""

    def __init__(self, cb):
        self._cb = cb
        self._first = True

    def reset(self):
        if not self._first:
            self._cb.reset()
        self._first = False

    def __getattr__(self, name):
        return getattr(self._cb, name)


def _start_attack(proc, args):
    import os
    import queue
    import subprocess
    import sys
    import tempfile
    import threading

    from hil.runner import ROOT

    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    proc._err = tempfile.TemporaryFile(mode="w+")  # noqa: SIM115 - closed by close()
    proc.argv = [sys.executable, "-m", "hil", "attack", *args]
    proc.proc = subprocess.Popen(proc.argv, stdout=subprocess.PIPE, stderr=proc._err,
                                 stdin=subprocess.DEVNULL, text=True, env=env)
    proc._lines = queue.Queue()
    threading.Thread(target=proc._reader, daemon=True).start()
    line = proc._lines.get(timeout=30)
    assert line.startswith("attack ready"), line


# -- hub and client ----------------------------------------------------------------------

def test_hub_serves_a_bounded_number_of_clients():
    with SocketcandHub(max_clients=2) as hub:
        socks = []
        try:
            for _ in range(3):
                s = socket.create_connection((hub.host, hub.port), timeout=2.0)
                socks.append(s)
            greetings = [s.recv(64) for s in socks]
            assert greetings[:2] == [b"< hi >", b"< hi >"]
            assert greetings[2].startswith(b"< error too many clients")
            assert socks[2].recv(64) == b""  # and closed
            assert hub.refused == 1
        finally:
            for s in socks:
                s.close()
    with pytest.raises(InputError, match="max_clients"):
        SocketcandHub(max_clients=0)


def test_client_reconnects_after_the_hub_dies_without_spinning_or_logging_much(caplog):
    caplog.set_level(logging.WARNING)
    hub = SocketcandHub().start()
    port = hub.port
    a = SocketcandBus("can0", port=port, backoff_max_s=0.2)
    b = SocketcandBus("can0", port=port, backoff_max_s=0.2)
    try:
        hub.close()
        cpu0, t0 = time.process_time(), time.perf_counter()
        while time.perf_counter() - t0 < 1.0:
            a.recv(timeout=0.05)
            try:
                a.send(can.Message(arbitration_id=0x120, is_extended_id=False, data=bytes(8)))
            except can.CanOperationError:
                pass
        cpu = (time.process_time() - cpu0) / (time.perf_counter() - t0)
        assert not a.connected
        hub2 = SocketcandHub(port=port).start()
        try:
            t0 = time.perf_counter()
            got = None
            while got is None and time.perf_counter() - t0 < 5.0:
                try:
                    b.send(can.Message(arbitration_id=0x321, is_extended_id=False,
                                       data=b"\x01\x02"))
                except can.CanOperationError:
                    pass
                got = a.recv(timeout=0.1)
            print(f"\nhub gone for 1 s: client CPU {100 * cpu:.1f} % of a core; frame "
                  f"after the restart: {got}; {len(caplog.records)} log lines")
            assert got is not None and got.arbitration_id == 0x321
            assert bytes(got.data) == b"\x01\x02"
        finally:
            hub2.close()
    finally:
        a.shutdown()
        b.shutdown()
    assert cpu < 0.3
    assert a.reconnects == 1 and b.reconnects == 1
    assert len(caplog.records) <= 4  # lost + reconnected, per client


def test_client_to_nothing_fails_in_one_line_within_its_timeout(caplog):
    caplog.set_level(logging.DEBUG)
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # a port with nothing listening
    t0 = time.perf_counter()
    with pytest.raises(can.CanInitializationError, match="refused"):
        SocketcandBus("can0", port=port, connect_timeout_s=0.5)
    assert time.perf_counter() - t0 < 3.0
    assert not [r for r in caplog.records if r.name.startswith(("hil", "can"))]


# -- the fallback the driver gets: motors only -----------------------------------------

def _motor_only_stop_s(v0, a_demand, vehicle, radius_m):
    """Time to stop from ``v0`` at the driver's demand ``a_demand`` with the four motors
    at most at their limit: force ``min(m a_demand, 4 N T_max / r, 4 P / v)`` (drag and
    rolling resistance, which help, left out). Below ``v_x`` the cap is constant; above
    it the power limit gives ``v dv/dt = -4 P / m``."""
    m = vehicle.chassis.mass_kg
    mo = vehicle.motor
    a_cap = min(a_demand, 4.0 * mo.gear_ratio * mo.max_torque_nm / (radius_m * m))
    p4 = 4.0 * min(mo.max_power_w, mo.max_regen_power_w)
    v_x = p4 / (m * a_cap)
    if v0 <= v_x:
        return v0 / a_cap
    return m * (v0 ** 2 - v_x ** 2) / (2.0 * p4) + v_x / a_cap


@pytest.mark.parametrize("controller", ["none", "abs", "coop"])
def test_booster_lost_with_release_fallback_the_motors_stop_the_car(controller):
    """The node goes silent at 1.0 s and the fallback releases the friction brakes: the
    controllers brake with the motors (MotorFallback) and the car stops no later than
    the motors alone can stop it from its speed at 1.0 s."""
    sc = Scenario(speed_kmh=100.0, road="mu=0.5", controller=controller, demand_g=0.4,
                  max_time_s=30.0)
    res, rep = run_hil(sc, HilConfig(faults=FaultConfig(silent_at_s=1.0), fallback="release"))
    s = res.summary
    t = res.time_s
    k = np.searchsorted(t, 1.0)
    v1 = res.traces["vehicle_speed_mps"][k]
    # the rolling radius: the free-rolling wheel's linear speed over its spin rate at t = 0
    r = res.traces["wheel_linear_speed_mps"][0, 0] / res.traces["wheel_speed_rad_s"][0, 0]
    # the fault is seen after 3 cycles, the motors answer within 2 more (10 ms delay,
    # 10 ms lag); the ramp-down of the friction brakes meanwhile only helps
    bound = 1.0 + 0.05 + _motor_only_stop_s(v1, sc.demand_decel_mps2, sc.vehicle, r)
    t_stop = s["stopping_time_s"] + sc.brake_start_s
    p = res.traces["booster_pressure_pa"]
    print(f"\n{controller}, booster lost at 1.0 s ({v1 * 3.6:.1f} km/h), release: stopped "
          f"at {t_stop:.2f} s (motors-only bound {bound:.2f} s)")
    assert s["stopped"] and s["hil_fault_active"]
    assert t_stop <= bound
    assert p[np.searchsorted(t, 1.5)] == 0.0  # the friction brakes are gone by then
    assert not any(s["wheel_locked"].values())
    tm = res.traces["motor_torque_nm"]
    assert np.all(np.abs(tm) <= sc.vehicle.motor.max_torque_nm + 1e-6)


# -- realtime: a spoofer thread against a cyclic node thread ------------------------------

class _ArmAt:
    """The ``none`` controller that switches an attacker on at ``t_arm`` and notes the
    CAN cycle it did so."""

    name = "none"
    period_s = 0.01
    signal_layout = ()

    def __init__(self, attacker, cb, t_arm):
        from mjcoop.sim.controller import NoController

        self._inner = NoController()
        self.signals = self._inner.signals
        self.att, self.cb, self.t_arm = attacker, cb, t_arm
        self.armed_cycle = None
        self.invalid_cycle = None
        self.valid_again = False

    def reset(self, ctx):
        self._inner.reset(ctx)

    def signal_slices(self):
        return {}

    def step(self, t_s, sensors, cmd):
        if t_s >= self.t_arm and self.armed_cycle is None:
            self.armed_cycle = self.cb.cycles
            self.att.active = True
        if self.armed_cycle is not None:
            invalid = self.cb.e2e_state == "INVALID"
            if invalid and self.invalid_cycle is None:
                self.invalid_cycle = self.cb.cycles
            elif not invalid and self.invalid_cycle is not None:
                self.valid_again = True
        self._inner.step(t_s, sensors, cmd)


@pytest.mark.parametrize("make", [lambda b: Spoofer(b, 0.0, mirror=True), Duplicator],
                         ids=["mirror spoofer", "duplicated stream"])
def test_realtime_attack_on_a_cyclic_node_is_detected(make):
    """Realtime, the node cyclic in a thread, the attacker in another thread from 0.6 s:
    the link is INVALID within a few cycles (2 by the rules; the margin is this shared
    machine's scheduling) and stays so."""
    from hil.can_booster import RealtimePacer

    sc = Scenario(speed_kmh=100.0, road="mu=0.5", controller="none", demand_g=0.2,
                  max_time_s=1.5)
    ch = f"rt-{uuid.uuid4()}"
    nb, ab, sb = (can.Bus(interface="virtual", channel=ch) for _ in range(3))
    node = BoosterNode(nb, sc.vehicle.booster, mode="cyclic")
    att = make(ab)
    att.active = False
    node.start_thread()
    att.start_thread()
    cb = CanBooster(sb, params=sc.vehicle.booster, mode="realtime")
    cb.pace = False
    cb.pacer = RealtimePacer(sc.vehicle.sim.timestep_s, cb.pacer.spin_s)
    ctrl = _ArmAt(att, cb, 0.6)
    try:
        res = run(sc, RunOptions(booster=cb, pacer=cb.pacer, controller=ctrl))
        rep = cb.report()
    finally:
        cb.close()
        att.stop()
        node.stop()
        for b in (nb, ab, sb):
            b.shutdown()
    # cycles are counted when the controller looks (every 10 ms): the state it sees in
    # cycle n was decided in cycle n - 1
    lat = ctrl.invalid_cycle - ctrl.armed_cycle if ctrl.invalid_cycle is not None else None
    print(f"\nrealtime: armed at cycle {ctrl.armed_cycle}, INVALID {lat} cycles later, "
          f"counts {rep['counts']}, overruns {rep['realtime']['hil_overruns']}")
    assert lat is not None and lat <= 5
    assert not ctrl.valid_again
    assert res.summary["hil_e2e_state"] == "INVALID" and res.summary["hil_fault_active"]


def test_motor_fallback_makes_up_the_shortfall_within_the_motor_limits():
    """Newton at the wheels: with no friction the four wheel torques add up to
    ``m a r`` (within the motors' torque limit); with the pedal pressure (which asks the
    friction brakes for exactly ``m a r``, mjcoop.sim.controller.pedal_pressure_pa) they add
    nothing; at speed the power limit ``P / w`` caps each wheel."""
    from mjcoop.inputs.params import GRAVITY_MPS2, VehicleParams
    from mjcoop.sim.controller import (
        ControllerContext,
        MotorFallback,
        Sensors,
        pedal_pressure_pa,
    )

    v = VehicleParams()
    r = 0.3
    fb = MotorFallback(ControllerContext(vehicle=v, rolling_radius_m=r,
                                         physics_timestep_s=0.001), 0.01)
    out = np.zeros(4)
    n = v.motor.gear_ratio
    a = 0.3 * GRAVITY_MPS2
    s = Sensors(wheel_speed_rad_s=np.full(4, 5.0 / r), demand_decel_mps2=a)
    fb.step(0.0, s, out)
    np.testing.assert_allclose(-n * out.sum(), v.chassis.mass_kg * a * r, rtol=1e-9)
    assert np.all(-n * out <= n * v.motor.max_torque_nm + 1e-9)
    s.booster_pressure_pa = pedal_pressure_pa(a, v, r)
    fb.step(0.01, s, out)
    np.testing.assert_allclose(out, 0.0, atol=1e-9)
    s.booster_pressure_pa = 0.0
    s.wheel_speed_rad_s[:] = 27.0 / r  # ~100 km/h: the power limit
    fb.step(0.02, s, out)
    np.testing.assert_allclose(-n * out, v.motor.max_regen_power_w / (27.0 / r), rtol=1e-9)
