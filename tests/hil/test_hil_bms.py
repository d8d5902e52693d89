"""The battery's regenerative limit on CAN (issue 16, item 3): ``BMS_RegenLimit``.

References independent of the code under test: cantools decoding the frames with the
DBC (not the encoder's inverse), the catalogue-checked CRC-8/SAE-J1850, the scenario's
profile as written, a test bench that encodes its frames with cantools itself, the
issue's thresholds (motor power within 2 % of the limit, coop efficiency >= 0.93 on
mu = 0.5 for the 16 kW -> 0 W step).
"""

from __future__ import annotations

import hashlib
import hmac
import uuid

import can
import cantools
import numpy as np
import pytest

from hil import HilConfig, crc8_sae_j1850, make_can_booster, run_hil
from hil.protocol import DBC_PATH
from mjcoop.errors import InputError
from mjcoop.inputs.params import VehicleParams
from mjcoop.inputs.scenario import Scenario, from_dict
from mjcoop.sim.loop import RunOptions, run

CYCLE = 0.01
DB = cantools.database.load_file(str(DBC_PATH), strict=True)
BMS = DB.get_message_by_name("BMS_RegenLimit")


def _regen_power_w(tr):
    """Each motor's regenerative power at the wheel (> 0 regenerating)."""
    gear = VehicleParams().motor.gear_ratio
    return -tr["motor_torque_nm"] * gear * tr["wheel_speed_rad_s"]


def _bench_frame(power_w: float, alive: int, bad_crc: bool = False) -> can.Message:
    """A bench BMS's frame, encoded with cantools and the catalogue CRC (not hil's codec)."""
    raw = BMS.encode({"BmsRgn_PowerLimitPerMotor": power_w, "BmsRgn_AliveCounter": alive % 16,
                      "BmsRgn_Checksum": 0}, strict=True)
    head = bytes((BMS.frame_id & 0xFF, BMS.frame_id >> 8))
    crc = crc8_sae_j1850(head + raw[:7]) ^ (0x5A if bad_crc else 0)
    data = raw[:7] + bytes((crc,))
    return can.Message(arbitration_id=BMS.frame_id, is_extended_id=False, data=data)


class Bench:
    """A test bench BMS on the bus: after the booster node answers each command (lockstep,
    in this process: deterministic), one frame with ``schedule(cycle)`` W (None: silent;
    ``("bad", w)``: a frame with a wrong checksum)."""

    def __init__(self, cb, channel: str, schedule, key: bytes | None = None):
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.cb = cb
        self.schedule = schedule
        self.alive = 0
        self.key = key
        self.fv = 1000
        self._serve = cb.node.service
        cb.node.service = self.service

    def service(self, timeout=0.0):
        n = self._serve(timeout)
        w = self.schedule(self.cb.cycles)
        if w is not None:
            bad = isinstance(w, tuple)
            frame = _bench_frame(w[1] if bad else w, self.alive, bad_crc=bad)
            self.bus.send(frame)
            self.alive += 1
            if self.key is not None:  # its authentication frame, MAC by the stdlib's hmac
                mac = hmac.digest(self.key, BMS.frame_id.to_bytes(2, "big") + bytes(frame.data)
                                  + self.fv.to_bytes(4, "big"), hashlib.sha256)[:4]
                auth = DB.get_message_by_name("BMS_RegenLimitAuth")
                data = auth.encode({"BmsRgnAuth_Freshness": self.fv,
                                    "BmsRgnAuth_Mac": int.from_bytes(mac, "big")})
                self.bus.send(can.Message(arbitration_id=auth.frame_id, is_extended_id=False,
                                          data=data))
                self.fv += 1
        return n

    def close(self):
        self.bus.shutdown()


def _run_with_bench(sc, schedule, bench_key=None, **cfg):
    ch = f"bms-{uuid.uuid4()}"
    with make_can_booster(sc, HilConfig(channel=ch, regen_limit_source="bus", **cfg)) as cb:
        bench = Bench(cb, ch, schedule, bench_key)
        try:
            res = run(sc, RunOptions(booster=cb, battery=cb))
            return res, cb.report()
        finally:
            bench.close()


def test_dbc_message_layout():
    assert (BMS.frame_id, BMS.length, BMS.cycle_time, BMS.senders) == (0x124, 8, 10, ["BMS"])
    sig = BMS.get_signal_by_name("BmsRgn_PowerLimitPerMotor")
    assert (sig.scale, sig.offset, sig.minimum, sig.maximum, sig.unit) == (1, 0, 0, 1e6, "W")
    # 16 kW = 0x3E80, Intel byte order from bit 0
    assert _bench_frame(16000.0, 0).data[:3] == bytes((0x80, 0x3E, 0x00))
    auth = DB.get_message_by_name("BMS_RegenLimitAuth")
    assert (auth.frame_id, auth.length) == (0x125, 8)


def test_published_limit_decodes_with_cantools_to_the_plants_limit():
    """Every cycle the run publishes the limit its motors obey: cantools' decode of each
    frame a listener on the bus receives is the scenario's profile at that cycle's time
    (16 kW, then 5 kW from 0.3 s), the CRC is the catalogue CRC, the counter counts."""
    profile = [[0.0, 16000.0], [0.3, 5000.0]]
    sc = from_dict({"speed_kmh": 60.0, "controller": "none", "road": "mu=0.5",
                    "max_time_s": 0.6, "battery": {"regen_limit_w": profile}})
    ch = f"bms-{uuid.uuid4()}"
    listener = can.Bus(interface="virtual", channel=ch)
    try:
        res, rep = run_hil(sc, HilConfig(channel=ch))
        frames = []
        while (m := listener.recv(timeout=0.0)) is not None:
            if m.arbitration_id == BMS.frame_id:
                frames.append(m)
    finally:
        listener.shutdown()
    assert len(frames) == rep["cycles"] == rep["bms"]["frames_sent"] > 50
    dec = [DB.decode_message(m.arbitration_id, bytes(m.data)) for m in frames]
    got = np.array([d["BmsRgn_PowerLimitPerMotor"] for d in dec])
    t = np.arange(len(frames)) * CYCLE
    expect = np.where(t >= 0.3 - 5e-4, 5000.0, 16000.0)
    np.testing.assert_array_equal(got, expect)
    # the plant's limit at those instants is the one on the bus
    tr = res.traces
    idx = np.searchsorted(tr["time_s"], t + 1e-3)  # just after each block tick
    np.testing.assert_array_equal(tr["regen_limit_w"][idx], got)
    assert [d["BmsRgn_AliveCounter"] for d in dec] == [i % 16 for i in range(len(dec))]
    head = bytes((0x24, 0x01))
    assert all(m.data[7] == crc8_sae_j1850(head + bytes(m.data[:7])) for m in frames)
    assert rep["bms"]["counts"] == {} and not rep["counts"]


def test_limit_from_the_bus_before_during_and_after_the_frames():
    """regen_limit_source = "bus": the scenario's value until the first frame; each valid
    frame's value, held between frames; a frame with a wrong CRC is not used; after a
    silence of timeout_cycles, 0 W (regeneration off), counted as a timeout."""

    def schedule(c):
        if c < 10:
            return None
        if c == 15:
            return ("bad", 9000.0)
        if c < 30:
            return 5000.0
        return None

    sc = Scenario(speed_kmh=60.0, road="dry_asphalt", controller="none", max_time_s=0.5,
                  regen_limit=((0.0, 16000.0),))
    res, rep = _run_with_bench(sc, schedule)
    tr = res.traces
    t, lim = tr["time_s"], tr["regen_limit_w"]
    # a frame taken in cycle n's exchange (t = n * 10 ms) is the limit from the next block
    # tick (5 ms later) on (a row shows the actuation of its instant)
    e = 1e-6
    assert (lim[t < 0.105 - e] == 16000.0).all()  # nothing on the bus yet: the scenario's
    assert (lim[(t > 0.105 - e) & (t < 0.325 - e)] == 5000.0).all()  # 9000 W (bad CRC) unused
    # the last frame in cycle 29; cycles 30-32 without one: INVALID at the end of cycle 32
    assert (lim[t > 0.325 - e] == 0.0).all()
    c = rep["bms"]["counts"]
    assert c["bad_checksum"] == 1 and c["timeout"] == 1 and "invalid" not in c
    assert rep["bms"]["state"] == "INVALID" and not rep["counts"]  # the booster's link clean
    assert res.summary["hil_bms_timeouts"] == 1


def test_a_step_to_zero_on_the_bus_hands_coops_braking_to_the_booster():
    """Issue 16's 16 kW -> 0 W step at 2 s, set by a bench on the bus (the scenario says
    16 kW throughout): the plant's limit follows the frame within a cycle, the motors'
    regenerative power stays within 2 % of it, coop's efficiency on mu = 0.5 from
    100 km/h >= 0.93, and the braking after the step is the booster's."""
    sc = from_dict({"speed_kmh": 100.0, "controller": "coop", "road": "mu=0.5",
                    "battery": {"regen_limit_w": 16000.0}})
    res, rep = _run_with_bench(sc, lambda c: 16000.0 if c < 200 else 0.0)
    s, tr = res.summary, res.traces
    t, lim = tr["time_s"], tr["regen_limit_w"]
    # the frame of cycle 200 (t = 2.00 s) is the limit from the next block tick on
    assert (lim[t < 2.005 - 1e-6] == 16000.0).all()
    assert (lim[t > 2.005 - 1e-6] == 0.0).all()
    power = _regen_power_w(tr)
    assert (power <= lim[:, None] * 1.02 + 1.0).all()  # 1 W: the 0 W case
    print(f"\nbus 16 kW -> 0 W at 2 s: efficiency {s['efficiency']:.3f}, stopping time "
          f"{s['stopping_time_s']:.3f} s, BMS {rep['bms']}")
    assert s["outcome"] == "stopped"
    assert s["efficiency"] >= 0.93, s["efficiency"]
    late = t > 2.1
    assert tr["booster_pressure_pa"][late].max() > tr["booster_pressure_pa"][t < 1.9].max()
    assert rep["bms"]["counts"] == {} and rep["bms"]["state"] == "VALID"


def test_bad_regen_limit_source_is_refused_in_one_line(tmp_path, capsys):
    with pytest.raises(InputError, match=r"^hil\.regen_limit_source: must be scenario or bus"):
        HilConfig.from_dict({"regen_limit_source": "bms"})
    from mjcoop.cli import main

    f = tmp_path / "bad.toml"
    f.write_text('[hil]\nregen_limit_source = "bms"\n')
    assert main(["brake", "--scenario", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "hil.regen_limit_source" in err


def test_with_a_key_the_limit_is_authenticated_both_ways(tmp_path):
    """With authentication on, each published limit frame is followed by its
    BMS_RegenLimitAuth frame (HMAC-SHA256 over identifier, data and freshness, computed
    here with the standard library); on the bus side, a bench's frames without their
    authentication frames are never used (the scenario's value stays), with them they
    are."""
    from hil.secoc import write_new_key

    key_file = tmp_path / "k.hex"
    key = write_new_key(key_file)
    sc = Scenario(speed_kmh=60.0, road="dry_asphalt", controller="none", max_time_s=0.3,
                  regen_limit=((0.0, 12000.0),))
    ch = f"bms-{uuid.uuid4()}"
    listener = can.Bus(interface="virtual", channel=ch)
    try:
        _res, rep = run_hil(sc, HilConfig(channel=ch, key_file=str(key_file)))
        msgs = []
        while (m := listener.recv(timeout=0.0)) is not None:
            msgs.append(m)
    finally:
        listener.shutdown()
    auth = DB.get_message_by_name("BMS_RegenLimitAuth")
    pairs = [(a, b) for a, b in zip(msgs, msgs[1:]) if a.arbitration_id == BMS.frame_id]
    assert len(pairs) == rep["cycles"] > 20
    fvs = []
    for frame, af in pairs:
        assert af.arbitration_id == auth.frame_id
        d = auth.decode(bytes(af.data))
        fv = d["BmsRgnAuth_Freshness"]
        mac = hmac.digest(key, (BMS.frame_id.to_bytes(2, "big") + bytes(frame.data)
                                + fv.to_bytes(4, "big")), hashlib.sha256)[:4]
        assert d["BmsRgnAuth_Mac"] == int.from_bytes(mac, "big")
        assert BMS.decode(bytes(frame.data))["BmsRgn_PowerLimitPerMotor"] == 12000.0
        fvs.append(fv)
    assert np.all(np.diff(fvs) == 1)

    res, rep = _run_with_bench(sc, lambda c: 3000.0, key_file=str(key_file))
    assert (res.traces["regen_limit_w"] == 12000.0).all()
    assert rep["bms"]["counts"]["auth_fail"] >= rep["cycles"] - 1
    assert rep["bms"]["state"] == "NODATA" and rep["bms"]["frames_ok"] == 0

    res, rep = _run_with_bench(sc, lambda c: 3000.0, bench_key=key, key_file=str(key_file))
    assert (res.traces["regen_limit_w"][res.traces["time_s"] > 0.005 - 1e-6] == 3000.0).all()
    assert rep["bms"]["counts"] == {} and rep["bms"]["state"] == "VALID"
