"""Independent references the bus tests check the project against: a bit-by-bit CRC-8 and
cantools' own ``dump`` command."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path


def crc8_bitwise(data: bytes) -> int:
    """CRC-8 SAE J1850 one bit at a time (no table): poly 0x1D, init 0xFF, xorout 0xFF."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def cantools_dump(path: Path) -> str:
    """``python -m cantools dump PATH``'s output; fails the test unless it exits 0 with nothing
    on stderr."""
    result = subprocess.run(
        [sys.executable, "-m", "cantools", "dump", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 0 and result.stderr == "", result.stderr
    return result.stdout
