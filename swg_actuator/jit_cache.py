"""Where numba keeps compiled kernels: one cache directory per version of the kernel source.

numba's ``cache=True`` checks only the source file of the function it
compiles, not the files of the njit functions it inlined; after an edit to
``model/dynamics.py`` the cached ``scenario._run`` would go on running the old
kernel.  Keying the cache directory on a digest of every module that holds
njit code (plus the numba and Python versions) makes a stale kernel
impossible while a warm start stays fast (~1 s instead of ~7 s of compiling).

numba unpickles the index files it finds in the cache directory, so the
directory must be the user's own: ``~/.cache/swg_actuator/numba`` (or under
``XDG_CACHE_HOME``), or, when the home is read-only, a directory in the
temporary directory that is checked to be owned by the user, not a symlink,
and closed to everyone else (mode 0700); a name already taken by someone else
or open to others is never used, a fresh private directory is made instead.

A user's own ``NUMBA_CACHE_DIR`` always wins.
"""

import hashlib
import os
from pathlib import Path
import stat
import sys
import tempfile

__all__ = ['configure', 'cache_dir', 'private_dir', 'KERNEL_MODULES']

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


def _is_private(path: Path) -> bool:
    """Return True if ``path`` is a real directory (no symlink) of ours that only we can open."""
    try:
        st = os.lstat(path)
    except OSError:
        return False
    return (stat.S_ISDIR(st.st_mode) and st.st_uid == os.getuid()
            and stat.S_IMODE(st.st_mode) & 0o077 == 0)


def private_dir(path: Path) -> Path:
    """Return ``path`` made (mode 0700) or found private, else a fresh private directory.

    ``path`` is used only if :func:`_is_private` holds for it after creation;
    an existing directory owned by another user, a symlink or one open to
    group/others is left alone, and ``tempfile.mkdtemp`` (mode 0700, an
    unpredictable name) next to it is returned instead.
    """
    try:
        os.mkdir(path, 0o700)
    except OSError:
        pass            # exists (checked next) or cannot be made (then not private)
    if _is_private(path):
        return path
    return Path(tempfile.mkdtemp(prefix=f'{path.name}-', dir=path.parent))


def cache_dir() -> Path:
    """Return the numba cache directory for the current kernel source (created)."""
    digest = _digest()
    base = Path(os.environ.get('XDG_CACHE_HOME') or Path.home() / '.cache')
    path = base / 'swg_actuator' / 'numba' / digest
    try:
        path.mkdir(parents=True, exist_ok=True, mode=0o700)
        (path / '.writable').touch()
        return path
    except OSError:
        pass
    # Read-only home (some CI sandboxes): a private per-user directory in the
    # temporary directory, which everyone can write to, so its name is checked.
    user = private_dir(Path(tempfile.gettempdir()) / f'swg_actuator-numba-{os.getuid()}')
    path = user / digest
    path.mkdir(exist_ok=True, mode=0o700)
    return path


def configure() -> None:
    """Point numba's cache at a directory named for the current kernel source (idempotent)."""
    global _configured
    if _configured or os.environ.get('NUMBA_CACHE_DIR'):
        return
    from numba.core import config
    config.CACHE_DIR = str(cache_dir())
    _configured = True
