"""Process lifetimes shared by the platform's children (workers, gateways, the transfer
server): none of them outlives the process that started it."""

from __future__ import annotations

import signal
import sys


def die_with_parent() -> None:
    """Linux: the process gets SIGTERM if the process that started it dies, even by
    SIGKILL, so no worker outlives its platform."""
    if sys.platform.startswith("linux"):
        import ctypes

        pr_set_pdeathsig = 1
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)
