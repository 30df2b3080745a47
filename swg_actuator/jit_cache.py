"""Where numba keeps compiled kernels: one cache directory per version of the kernel source.

numba's ``cache=True`` checks only the source file of the function it
compiles, not the files of the njit functions it inlined; after an edit to
``model/dynamics.py`` the cached ``scenario._run`` would go on running the old
kernel.  Keying the cache directory on a digest of every module that holds
njit code (plus the numba and Python versions) makes a stale kernel
impossible while a warm start stays fast (~1 s instead of ~7 s of compiling).

A user's own ``NUMBA_CACHE_DIR`` always wins.
"""

import hashlib
import os
from pathlib import Path
import sys
import tempfile

__all__ = ['configure', 'KERNEL_MODULES']

_PACKAGE = Path(__file__).resolve().parent
#: Modules that define njit functions (relative to the package).
KERNEL_MODULES = ('model/dynamics.py', 'model/joints.py', 'control/law.py', 'control/drive.py',
                  'control/signals.py', 'scenario.py')
_configured = False


def _digest() -> str:
    import numba
    h = hashlib.sha256(f'{numba.__version__} {sys.version}'.encode())
    for rel in KERNEL_MODULES:
        h.update((_PACKAGE / rel).read_bytes())
    return h.hexdigest()[:16]


def configure() -> None:
    """Point numba's cache at a directory named for the current kernel source (idempotent)."""
    global _configured
    if _configured or os.environ.get('NUMBA_CACHE_DIR'):
        return
    from numba.core import config
    base = Path(os.environ.get('XDG_CACHE_HOME') or Path.home() / '.cache')
    path = base / 'swg_actuator' / 'numba' / _digest()
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / '.writable'
        probe.touch()
    except OSError:
        # Read-only home (some CI sandboxes): a per-user temp dir still caches.
        path = Path(tempfile.gettempdir()) / f'swg_actuator-numba-{os.getuid()}' / _digest()
        path.mkdir(parents=True, exist_ok=True)
    config.CACHE_DIR = str(path)
    _configured = True
