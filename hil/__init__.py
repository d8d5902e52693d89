"""Hardware-in-the-loop over CAN for the electric booster (issue 6).

The simulation side (:class:`CanBooster`) replaces the booster block of the step loop;
the booster ECU is the emulated :class:`BoosterNode` (same model plus a pressure
sensor) or a real booster on a real bus. ``booster.dbc`` is the interface. See
``docs/hil.md``.

Entry points for the CLI: :func:`run_hil`, :func:`make_can_booster`,
:func:`bench_realtime`, :func:`main_booster_node`, :func:`main_hub`.
"""

from .can_booster import CanBooster, HilConnectError, RealtimePacer, detection_latency
from .faults import DETECTION_CYCLES, FaultConfig
from .hub import SocketcandHub, main_hub
from .logs import CanLog, decode_log, read_log
from .node import BoosterNode, PressureSensor, main_booster_node
from .protocol import DBC_PATH, Codec, crc8_sae_j1850, frame_checksum, load_db, open_bus
from .runner import (
                     HilConfig,
                     NodeProcess,
                     add_cli_arguments,
                     bench_realtime,
                     config_from_args,
                     format_bench_realtime,
                     make_can_booster,
                     run_hil,
)

__all__ = [
                     "DBC_PATH",
                     "DETECTION_CYCLES",
                     "BoosterNode",
                     "CanBooster",
                     "CanLog",
                     "Codec",
                     "FaultConfig",
                     "HilConfig",
                     "HilConnectError",
                     "NodeProcess",
                     "PressureSensor",
                     "RealtimePacer",
                     "SocketcandHub",
                     "add_cli_arguments",
                     "bench_realtime",
                     "config_from_args",
                     "crc8_sae_j1850",
                     "decode_log",
                     "detection_latency",
                     "format_bench_realtime",
                     "frame_checksum",
                     "load_db",
                     "main_booster_node",
                     "main_hub",
                     "make_can_booster",
                     "open_bus",
                     "read_log",
                     "run_hil",
]
