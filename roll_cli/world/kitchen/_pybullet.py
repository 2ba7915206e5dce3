"""Import pybullet once, without its build banner on the terminal.

pybullet's C extension prints "pybullet build time: ..." on the process's stderr when it
is imported; roll's commands keep their output for results and errors.
"""

from __future__ import annotations

import os
import sys
from types import ModuleType


def import_pybullet() -> ModuleType:
    """Import and return :mod:`pybullet`, with file descriptor 2 muted for the import."""
    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            import pybullet
    finally:
        os.dup2(saved, 2)
        os.close(saved)
    return pybullet
