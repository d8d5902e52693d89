"""A pseudo-terminal for the tests of progress bars (the CLI draws one only on a terminal)."""

from __future__ import annotations

import contextlib
import fcntl
import os
import pty
import struct
import sys
import termios
import threading


@contextlib.contextmanager
def terminal_stderr(monkeypatch):
    """sys.stderr on a pseudo-terminal 100 columns wide; yields the bytes it shows."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    term = os.fdopen(slave, "w", buffering=1, encoding="utf-8")
    shown = bytearray()

    def drain():  # the terminal's buffer is small: read while the command writes
        while True:
            try:
                data = os.read(master, 65536)
            except OSError:  # the slave side closed
                return
            if not data:
                return
            shown.extend(data)

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    monkeypatch.setattr(sys, "stderr", term)
    try:
        yield shown
    finally:
        monkeypatch.undo()
        term.close()
        reader.join(timeout=10)
        os.close(master)
