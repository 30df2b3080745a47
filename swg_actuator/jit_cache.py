"""Where numba keeps compiled kernels: one cache directory per version of the kernel source.

numba's ``cache=True`` checks only the source file of the function it
compiles, not the files of the njit functions it inlined; after an edit to
``model/dynamics.py`` the cached ``scenario._run`` would go on running the old
kernel.  Keying the cache directory on a digest of every module that holds
njit code (plus the numba and Python versions) makes a stale kernel
impossible while a warm start stays fast (~1 s instead of ~30 s of compiling).

numba unpickles the index files it finds in the cache directory, so the
directory must be the user's own: ``~/.cache/swg_actuator/numba`` (or under
``XDG_CACHE_HOME``), or, when the home is read-only, a directory in the
temporary directory that is checked to be owned by the user, not a symlink,
and closed to everyone else (mode 0700); a name already taken by someone else
or open to others is never used, a fresh private directory is made instead.

Inside that directory a module's kernels live under the module's path in the
package (``model/``, ``control/``, ``.``), not under a hash of its absolute path
as numba's own locator files them: every checkout and every install of one
kernel version (a clone, ``colcon build``'s copy, the source tree) then loads the
same compiled kernels instead of compiling them again for ~30 s at a node's
start.  numba still checks each index against a hash of the source file's
contents.

A user's own ``NUMBA_CACHE_DIR`` always wins (with numba's own locator).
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


def _package_locator():
    """Return numba's user-directory locator, filing our modules by package path."""
    from numba.core import caching, config

    class PackageCacheLocator(caching.UserProvidedCacheLocator):
        """``<cache_dir()>/<the module's directory in the package>`` for our kernels."""

        def __init__(self, py_func, py_file):
            super().__init__(py_func, py_file)
            rel = Path(py_file).resolve().parent.relative_to(_PACKAGE)
            self._cache_path = os.path.join(config.CACHE_DIR, str(rel))

        @classmethod
        def from_function(cls, py_func, py_file):
            if _PACKAGE not in Path(py_file).resolve().parents:
                return None                   # not ours: numba's locators decide
            return super().from_function(py_func, py_file)
    return PackageCacheLocator


def configure() -> None:
    """Point numba's cache at a directory named for the current kernel source (idempotent)."""
    global _configured
    if _configured or os.environ.get('NUMBA_CACHE_DIR'):
        return
    from numba.core import caching, config
    config.CACHE_DIR = str(cache_dir())
    # First in the list numba asks (CacheImpl._locator_classes, numba's own
    # extension point; requirements.txt pins numba).
    caching.CacheImpl._locator_classes.insert(0, _package_locator())
    _configured = True
