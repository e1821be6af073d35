"""The seal the FMUs' native loader puts around a serialized FMU state, written again from its
description (docs/reliability.md, "The loader refuses what pythonfmu takes"), for the tests that
read or forge serialized states: ``b"PZASTAT1"``, the payload's length and its 64-bit FNV-1a
hash (little-endian, 8 bytes each), then the payload (the JSON of ``pza_fmu_src/slave.py``).

FNV-1a from its definition (offset basis 14695981039346656037, prime 1099511628211, xor then
multiply, mod 2^64): no package of this environment provides it.
"""
from __future__ import annotations

import struct

MAGIC = b"PZASTAT1"
HEADER = 24


def fnv1a64(data: bytes) -> int:
    h = 14695981039346656037
    for b in data:
        h = ((h ^ b) * 1099511628211) & 0xFFFFFFFFFFFFFFFF
    return h


def seal(payload: bytes) -> bytes:
    """``payload`` as the loader serializes it."""
    return MAGIC + struct.pack("<QQ", len(payload), fnv1a64(payload)) + payload


def unseal(data: bytes) -> bytes:
    """The payload of a sealed state; AssertionError when the seal does not match."""
    data = bytes(data)
    assert data[:8] == MAGIC, data[:8]
    length, digest = struct.unpack("<QQ", data[8:HEADER])
    payload = data[HEADER:]
    assert length == len(payload) and digest == fnv1a64(payload), (length, len(payload))
    return payload
