"""pybullet's C code prints a banner on stdout at import and connect ("pybullet build time …",
"argv[0]="; the first on stderr), which mixes into a command's own output (a JSON line, a table,
progress bars): hide it. Python's own errors are raised, not printed, so none is lost."""

import ctypes
import os
import sys
from contextlib import contextmanager

try:
    _fflush = ctypes.CDLL(None).fflush
except (OSError, AttributeError):  # no C library to flush: the banner may show, nothing breaks
    _fflush = None


@contextmanager
def quiet_c_stdout():
    """File descriptors 1 and 2 go to /dev/null meanwhile; C's buffers are flushed on both sides."""
    if _fflush is None:
        yield
        return
    sys.stdout.flush()
    sys.stderr.flush()
    _fflush(None)
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)
    os.close(devnull)
    try:
        yield
    finally:
        _fflush(None)
        for fd, copy in zip((1, 2), saved):
            os.dup2(copy, fd)
            os.close(copy)
