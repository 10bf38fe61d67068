"""Unix-domain socket paths: the kernel limits them to 107 bytes (sun_path), which deep run directories
(pytest's temporary folders, long session names) exceed. Such a socket lives in a short private folder
under the system temp directory instead; callers publish the actual path (endpoints.json)."""

from __future__ import annotations

import tempfile
from pathlib import Path

MAX_PATH = 100  # leave room below the 107-byte sun_path limit


def socket_path(preferred: Path) -> str:
    if len(str(preferred)) <= MAX_PATH:
        return str(preferred)
    short = Path(tempfile.mkdtemp(prefix="raess-"))
    return str(short / preferred.name)


def release(path: str) -> None:
    """Remove the short private folder of a socket made by :func:`socket_path` (once the socket is gone)."""
    parent = Path(path).parent
    if parent.name.startswith("raess-") and parent.parent == Path(tempfile.gettempdir()):
        for leftover in parent.iterdir():
            leftover.unlink(missing_ok=True)
        parent.rmdir()
