"""The XCP key of a seed: the master's side of the firmware's seed and key (``dg_xcp_key`` in
firmware/src/dg_xcp.c; this is its one mirror, and a test holds the two to each other).

The seed's 4 bytes are read as a big-endian word s; k = s ^ SECRET ^ (resource * GOLDEN) modulo
2^32; then three rounds of an xorshift32 step (13, 17, 5) and a multiplication by an odd constant;
the key is k's 4 bytes, big-endian. :func:`key_for` has the signature pyxcp calls its
``seed_n_key_function`` with.
"""

from __future__ import annotations

__all__ = ["SECRET", "key_for"]

SECRET = 0x5EED4D67  # DG_XCP_KEY_SECRET in dg_xcp.c
GOLDEN = 0x9E3779B9
MULT = 0x2545F491
MASK = 0xFFFFFFFF
SEED_BYTES = 4


def _xorshift32(v: int) -> int:
    v ^= (v << 13) & MASK
    v ^= v >> 17
    v ^= (v << 5) & MASK
    return v


def key_for(resource: int, seed: bytes) -> bytes:
    """The key that unlocks ``resource`` (1 CAL_PAG, 4 DAQ) for ``seed`` (4 bytes, as GET_SEED gave it).

    Raises
    ------
    ValueError
        If the seed is not 4 bytes long or the resource is not a byte.
    """
    seed = bytes(seed)
    if len(seed) != SEED_BYTES:
        raise ValueError(f"the firmware's seeds are {SEED_BYTES} bytes, not {len(seed)}")
    if not 0 <= resource <= 0xFF:
        raise ValueError(f"resource {resource} is not a byte")
    k = int.from_bytes(seed, "big") ^ SECRET ^ ((resource * GOLDEN) & MASK)
    for _ in range(3):
        k = (_xorshift32(k) * MULT) & MASK
    return k.to_bytes(4, "big")
