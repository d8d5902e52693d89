"""The booster CAN interface of ``booster.dbc``: encoding, checksum and frame checks.

Every frame is encoded and decoded by cantools from the DBC, by message name, with
``strict=True`` and scaling on; no byte is packed by hand. The checksum is computed over
the bytes cantools produced:

    CRC-8/SAE-J1850 (polynomial 0x1D, initial value 0xFF, final XOR 0xFF, not reflected;
    check value 0x4B for b"123456789") over the 11-bit identifier as two bytes, low
    byte first, followed by every data byte except the checksum byte (byte 7).

The transmitter encodes the message with the checksum signal 0, computes the CRC over
those bytes and encodes again with the checksum signal set (cantools again). Including
the identifier makes a frame that arrives under the wrong identifier fail the check
(AUTOSAR E2E-style "data ID"). The receiver recomputes it over the received bytes.

Alive counters are 4 bits, incremented by 1 (mod 16) on every frame a node sends.
"""

from __future__ import annotations

import functools
import os
import signal
import threading
from dataclasses import dataclass
from pathlib import Path

DBC_PATH = Path(__file__).with_name("booster.dbc")

CMD_MSG = "VCU_BoosterCmd"
STATUS_MSG = "BST_Status"
CMD_AUTH_MSG = "VCU_BoosterCmdAuth"
STATUS_AUTH_MSG = "BST_StatusAuth"
BMS_MSG = "BMS_RegenLimit"
BMS_AUTH_MSG = "BMS_RegenLimitAuth"

# command signals
CMD_PRESSURE = "BstCmd_PressureReq"
CMD_MODE = "BstCmd_Mode"
CMD_ALIVE = "BstCmd_AliveCounter"
CMD_CRC = "BstCmd_Checksum"
# status signals
ST_PRESSURE = "BstSt_Pressure"
ST_STATE = "BstSt_State"
ST_ALIVE = "BstSt_AliveCounter"
ST_ECHO = "BstSt_CmdAliveEcho"
ST_CRC = "BstSt_Checksum"
# battery-management signals
BMS_POWER = "BmsRgn_PowerLimitPerMotor"
BMS_ALIVE = "BmsRgn_AliveCounter"
BMS_CRC = "BmsRgn_Checksum"
ST_FAULT_BITS = ("BstSt_FltCmdTimeout", "BstSt_FltCmdChecksum", "BstSt_FltCmdAlive",
                 "BstSt_FltSensor", "BstSt_FltActuator")
# authentication frames (hil.secoc): {message: (freshness signal, MAC signal)}
AUTH_SIGNALS = {CMD_AUTH_MSG: ("BstCmdAuth_Freshness", "BstCmdAuth_Mac"),
                STATUS_AUTH_MSG: ("BstStAuth_Freshness", "BstStAuth_Mac"),
                BMS_AUTH_MSG: ("BmsRgnAuth_Freshness", "BmsRgnAuth_Mac")}

# BstCmd_Mode
MODE_STANDBY, MODE_PRESSURE_CONTROL, MODE_RESET = 0, 1, 2
# BstSt_State
STATE_INIT, STATE_STANDBY, STATE_ACTIVE, STATE_DEGRADED, STATE_FAULT = 0, 1, 2, 3, 4

PA_PER_BAR = 1e5
ALIVE_MOD = 16


def _crc8_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC_TABLE = _crc8_table()


def crc8_sae_j1850(data: bytes | bytearray, init: int = 0xFF) -> int:
    """CRC-8/SAE-J1850 of ``data`` (init 0xFF, xorout 0xFF)."""
    crc = init
    t = _CRC_TABLE
    for b in data:
        crc = t[crc ^ b]
    return crc ^ 0xFF


def frame_checksum(frame_id: int, data: bytes | bytearray, crc_byte: int = 7) -> int:
    """The checksum of a frame: CRC over the identifier (2 bytes, low first) and every
    data byte except ``crc_byte``."""
    head = bytes((frame_id & 0xFF, (frame_id >> 8) & 0xFF))
    body = bytes(data[:crc_byte]) + bytes(data[crc_byte + 1:])
    return crc8_sae_j1850(head + body)


@functools.lru_cache(maxsize=4)
def load_db(path: str | None = None):
    """The booster database (cantools), cached."""
    # imported here, not at module level: cantools pulls in python-can and its log
    # formats (asammdf, pandas, sympy), 1-2 s that `mjcoop brake` without CAN must not pay
    import cantools

    return cantools.database.load_file(str(path or DBC_PATH), strict=True)


@dataclass
class Status:
    """A decoded, checked status frame (pressure in Pa)."""

    pressure_pa: float
    state: int
    alive: int
    echo: int
    fault_bits: int
    """BstSt_Flt* as bits 0..4 in the order of :data:`ST_FAULT_BITS`."""


@dataclass
class Command:
    """A decoded, checked command frame (pressure in Pa)."""

    pressure_pa: float
    mode: int
    alive: int


@dataclass
class RegenLimit:
    """A decoded, checked ``BMS_RegenLimit`` frame."""

    power_w: float
    """The regenerative power limit per motor, W."""
    alive: int


class Codec:
    """Encode and check the messages of the database (the booster's command and status,
    the battery's regenerative limit, their authentication frames).

    ``check_*`` return ``(kind, value)``: ``kind`` is ``"ok"`` with the decoded
    :class:`Command` / :class:`Status`, or the reason for rejecting the frame:
    ``"foreign_id"``, ``"bad_length"``, ``"bad_checksum"``, ``"decode_error"``,
    ``"error_frame"``. They never raise.
    """

    def __init__(self, dbc_path: str | None = None):
        db = load_db(dbc_path)
        self.db = db
        self.cmd = db.get_message_by_name(CMD_MSG)
        self.status = db.get_message_by_name(STATUS_MSG)
        self.cmd_id = self.cmd.frame_id
        self.status_id = self.status.frame_id
        self.cmd_len = self.cmd.length
        self.status_len = self.status.length
        self._cmd_crc_byte = self._crc_byte(self.cmd, CMD_CRC)
        self._st_crc_byte = self._crc_byte(self.status, ST_CRC)
        sig = self.cmd.get_signal_by_name(CMD_PRESSURE)
        self.cmd_max_pa = float(sig.maximum) * PA_PER_BAR
        self.cmd_lsb_pa = float(sig.scale) * PA_PER_BAR
        sig = self.status.get_signal_by_name(ST_PRESSURE)
        self.status_max_pa = float(sig.maximum) * PA_PER_BAR
        self.status_lsb_pa = float(sig.scale) * PA_PER_BAR
        self.cmd_auth = db.get_message_by_name(CMD_AUTH_MSG)
        self.status_auth = db.get_message_by_name(STATUS_AUTH_MSG)
        self.cmd_auth_id = self.cmd_auth.frame_id
        self.status_auth_id = self.status_auth.frame_id
        self.bms = db.get_message_by_name(BMS_MSG)
        self.bms_id = self.bms.frame_id
        self.bms_len = self.bms.length
        self._bms_crc_byte = self._crc_byte(self.bms, BMS_CRC)
        sig = self.bms.get_signal_by_name(BMS_POWER)
        self.bms_max_w = float(sig.maximum)
        self.bms_auth = db.get_message_by_name(BMS_AUTH_MSG)
        self.bms_auth_id = self.bms_auth.frame_id

    @staticmethod
    def _crc_byte(msg, name: str) -> int:
        s = msg.get_signal_by_name(name)
        if s.length != 8 or s.start % 8 or s.byte_order != "little_endian":
            raise ValueError(f"{msg.name}.{name}: the checksum must be a whole byte")
        return s.start // 8

    @property
    def cycle_s(self) -> float:
        """The command message's cycle time from the DBC (GenMsgCycleTime), seconds."""
        return (self.cmd.cycle_time or 10) / 1000.0

    # -- encoding ---------------------------------------------------------------
    def _encode(self, msg, crc_name: str, crc_byte: int, values: dict) -> bytes:
        values[crc_name] = 0
        raw = msg.encode(values, scaling=True, strict=True)
        values[crc_name] = frame_checksum(msg.frame_id, raw, crc_byte)
        return msg.encode(values, scaling=True, strict=True)

    def encode_command(self, pressure_pa: float, mode: int, alive: int) -> bytes:
        """Command frame data. ``pressure_pa`` is clamped to the DBC range first (strict
        encoding refuses out-of-range values)."""
        bar = min(max(float(pressure_pa), 0.0), self.cmd_max_pa) / PA_PER_BAR
        return self._encode(self.cmd, CMD_CRC, self._cmd_crc_byte,
                            {CMD_PRESSURE: bar, CMD_MODE: int(mode),
                             CMD_ALIVE: int(alive) % ALIVE_MOD})

    def encode_status(self, pressure_pa: float, state: int, alive: int, echo: int,
                      fault_bits: int = 0) -> bytes:
        bar = min(max(float(pressure_pa), 0.0), self.status_max_pa) / PA_PER_BAR
        values = {ST_PRESSURE: bar, ST_STATE: int(state), ST_ALIVE: int(alive) % ALIVE_MOD,
                  ST_ECHO: int(echo) % ALIVE_MOD}
        for i, name in enumerate(ST_FAULT_BITS):
            values[name] = (int(fault_bits) >> i) & 1
        return self._encode(self.status, ST_CRC, self._st_crc_byte, values)

    def encode_regen_limit(self, power_w: float, alive: int) -> bytes:
        """``BMS_RegenLimit`` frame data: ``power_w`` (per motor) clamped to the DBC range
        and rounded to the signal's 1 W by cantools."""
        w = min(max(float(power_w), 0.0), self.bms_max_w)
        return self._encode(self.bms, BMS_CRC, self._bms_crc_byte,
                            {BMS_POWER: w, BMS_ALIVE: int(alive) % ALIVE_MOD})

    def encode_auth(self, msg, freshness: int, mac: int) -> bytes:
        """Data of an authentication frame (``msg``: :attr:`cmd_auth`,
        :attr:`status_auth` or :attr:`bms_auth`)."""
        fv, mc = AUTH_SIGNALS[msg.name]
        return msg.encode({fv: int(freshness), mc: int(mac)}, scaling=False, strict=True)

    def decode_auth(self, msg, frame) -> tuple[int, int] | None:
        """``(freshness, mac)`` of a received authentication frame, or None when it is
        not one (identifier, length, error/remote frame, undecodable)."""
        if getattr(frame, "is_error_frame", False) or getattr(frame, "is_remote_frame", False):
            return None
        if frame.arbitration_id != msg.frame_id or frame.is_extended_id:
            return None
        data = bytes(frame.data)
        if frame.dlc != msg.length or len(data) != msg.length:
            return None
        try:
            d = msg.decode(data, decode_choices=False, scaling=False)
        except Exception:  # noqa: BLE001 - a receiver must survive any payload
            return None
        fv, mc = AUTH_SIGNALS[msg.name]
        return int(d[fv]), int(d[mc])

    # -- checking ---------------------------------------------------------------
    def _check(self, msg, frame_id: int, length: int, crc_byte: int, dbc_msg):
        if getattr(msg, "is_error_frame", False) or getattr(msg, "is_remote_frame", False):
            return "error_frame", None
        if msg.arbitration_id != frame_id or msg.is_extended_id:
            return "foreign_id", None
        data = bytes(msg.data)
        if msg.dlc != length or len(data) != length:
            return "bad_length", None
        if frame_checksum(frame_id, data, crc_byte) != data[crc_byte]:
            return "bad_checksum", None
        try:
            return "ok", dbc_msg.decode(data, decode_choices=False, scaling=True)
        except Exception:  # noqa: BLE001 - a receiver must survive any payload
            return "decode_error", None

    def check_command(self, msg):
        kind, d = self._check(msg, self.cmd_id, self.cmd_len, self._cmd_crc_byte, self.cmd)
        if kind != "ok":
            return kind, None
        return "ok", Command(float(d[CMD_PRESSURE]) * PA_PER_BAR, int(d[CMD_MODE]),
                             int(d[CMD_ALIVE]))

    def check_status(self, msg):
        kind, d = self._check(msg, self.status_id, self.status_len, self._st_crc_byte,
                              self.status)
        if kind != "ok":
            return kind, None
        bits = 0
        for i, name in enumerate(ST_FAULT_BITS):
            if d[name]:
                bits |= 1 << i
        return "ok", Status(float(d[ST_PRESSURE]) * PA_PER_BAR, int(d[ST_STATE]),
                            int(d[ST_ALIVE]), int(d[ST_ECHO]), bits)

    def check_regen_limit(self, msg):
        kind, d = self._check(msg, self.bms_id, self.bms_len, self._bms_crc_byte, self.bms)
        if kind != "ok":
            return kind, None
        return "ok", RegenLimit(float(d[BMS_POWER]), int(d[BMS_ALIVE]))


def open_bus(interface: str = "virtual", channel: str | int | None = "mjcoop-hil",
             bitrate: int | None = None, **kwargs):
    """A python-can bus for any interface (``virtual``, ``socketcan``, ``pcan``,
    ``kvaser``, ``vector``, ``socketcand``, ...). ``kwargs`` go to the interface
    (e.g. ``host``/``port`` for socketcand, ``app_name`` for vector). ``socketcand`` is
    :class:`hil.socketcand.SocketcandBus` (backs off and reconnects; why: its module
    docstring)."""
    # lazy: start-up time (python-can and its interfaces load only when a bus is opened)
    import can

    from .socketcand import SocketcandBus  # lazy: only the socketcand interface needs it

    kw = dict(kwargs)
    if bitrate is not None:
        kw["bitrate"] = int(bitrate)
    if interface == "socketcand":
        kw.pop("bitrate", None)  # the server's interface has its own
        return SocketcandBus(channel, **kw)
    if channel is not None:
        kw["channel"] = channel
    return can.Bus(interface=interface, **kw)


def drain(bus, handle, timeout: float | None = 0.0) -> int:
    """Hand every frame waiting on ``bus`` to ``handle`` (the first waited for up to
    ``timeout``); a bus error ends the drain. Returns the number of frames handled."""
    import can  # lazy: start-up time (python-can is loaded with the bus that is drained)

    k = 0
    t = timeout
    while True:
        try:
            msg = bus.recv(timeout=t)
        except can.CanError:
            return k
        if msg is None:
            return k
        handle(msg)
        k += 1
        t = 0.0


class ThreadedService:
    """``start_thread`` / ``stop`` for a service whose ``run(stop=Event, ...)`` loops until
    the event is set (the booster node, the test attackers)."""

    thread_name = "service"

    def _init_thread(self) -> None:
        self._stop = threading.Event()
        self._thread = None

    def start_thread(self, **kw) -> threading.Thread:
        """Serve in a daemon thread (stop with :meth:`stop`)."""
        self._stop.clear()
        self._thread = threading.Thread(target=self.run, kwargs={"stop": self._stop, **kw},
                                        name=self.thread_name, daemon=True)
        self._thread.start()
        return self._thread

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None


def child_stop_event() -> threading.Event:
    """For a tool that runs as a child process (the booster node, the test attackers): an
    event set by SIGTERM or SIGINT, or when the parent process has gone (re-parented), so
    that an orphaned child ends by itself."""
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        try:
            signal.signal(sig, lambda *_: stop.set())
        except ValueError:  # not the main thread
            pass
    parent = os.getppid()

    def watch_parent():
        while not stop.wait(0.5):
            if os.getppid() != parent:
                stop.set()

    threading.Thread(target=watch_parent, daemon=True, name="mjcoop-parent-watch").start()
    return stop


def parse_bus_args(items) -> dict:
    """``["host=127.0.0.1", "port=29536", "tcp_tune=true"]`` -> kwargs (ints, floats and
    booleans converted)."""
    out = {}
    for item in items or ():
        if "=" not in item:
            raise ValueError(f"--bus-arg: expected KEY=VALUE, got {item!r}")
        key, val = item.split("=", 1)
        low = val.lower()
        if low in ("true", "false"):
            out[key] = low == "true"
            continue
        try:
            out[key] = int(val, 0)
            continue
        except ValueError:
            pass
        try:
            out[key] = float(val)
        except ValueError:
            out[key] = val
    return out
