"""CRC-32 (IEEE, zlib's polynomial) for MCAP records: ISA-L's SIMD version (~5x zlib's here,
11.7 vs 2.1 GB/s) when python-isal is installed, zlib's otherwise; identical values."""

from __future__ import annotations

try:
    from isal.isal_zlib import crc32
except ImportError:  # pragma: no cover - isal ships wheels for the supported platforms
    from zlib import crc32

__all__ = ["crc32"]
