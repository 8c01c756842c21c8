"""Inter-process plumbing shared by the worker processes (recorder, vision)."""

from __future__ import annotations


def enlarge_pipe(fd: int, size_bytes: int = 1 << 20) -> None:
    """Give a pipe room for a whole 1080p JPEG (Linux), so one write() sends a whole message.

    With the default 64 KiB a large message goes in pieces, and a reader that saw the first
    bytes waits for a writer that may not be scheduled: that wait would land in a control tick.
    """
    try:
        import fcntl

        fcntl.fcntl(fd, getattr(fcntl, "F_SETPIPE_SZ", 1031), size_bytes)
    except (ImportError, OSError):
        pass  # other systems, or a lower pipe-max-size: smaller writes, same correctness
