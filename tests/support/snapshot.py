"""What is on disk under some folders, to compare before and after a command: the proof that a
refused input or a failed write changed nothing."""

from __future__ import annotations

import hashlib
from pathlib import Path


def snapshot(*roots: Path) -> dict[str, tuple | None]:
    """Every file and folder under ``roots``: kind, size, modification time and content hash."""
    out: dict[str, tuple | None] = {}
    for root in map(Path, roots):
        if not root.exists():
            out[str(root)] = None
            continue
        for p in [root, *sorted(root.rglob("*"))]:
            st = p.stat()
            digest = hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else None
            out[str(p)] = (p.is_dir(), st.st_size, st.st_mtime_ns, digest)
    return out
