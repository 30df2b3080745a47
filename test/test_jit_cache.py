"""The numba cache directory: private to the user, keyed on every module with njit code.

Specification: numba unpickles index files from its cache directory, so the
fallback under the shared temporary directory is used only if it is a real
directory owned by the user with mode 0700; one that is open to others, a
symlink or owned by another user is left alone and a fresh private directory
is used instead.  Every module of the package that defines njit functions is
in ``KERNEL_MODULES`` (else an edit to it could leave a stale cached kernel).
"""

import json
import os
from pathlib import Path
import re
import shutil
import stat
import subprocess
import sys
import tempfile

import pytest

from swg_actuator import jit_cache

PACKAGE = Path(jit_cache.__file__).resolve().parent


def _mode(path):
    return stat.S_IMODE(os.lstat(path).st_mode)


def test_every_module_with_njit_code_is_a_kernel_module():
    jitted = sorted(str(p.relative_to(PACKAGE)) for p in PACKAGE.rglob('*.py')
                    if re.search(r'^\s*@(numba\.)?njit\b', p.read_text(), re.M))
    assert 'model/dynamics.py' in jitted          # the search finds what it must
    assert set(jitted) <= set(jit_cache.KERNEL_MODULES), (
        f'add to jit_cache.KERNEL_MODULES: {sorted(set(jitted) - set(jit_cache.KERNEL_MODULES))}')
    for rel in jit_cache.KERNEL_MODULES:
        assert (PACKAGE / rel).is_file(), rel


def test_private_dir_is_made_with_mode_0700(tmp_path):
    path = jit_cache.private_dir(tmp_path / 'cache')
    assert path == tmp_path / 'cache' and _mode(path) == 0o700
    assert jit_cache.private_dir(path) == path        # found again: reused


def test_directory_open_to_others_is_not_used(tmp_path):
    shared = tmp_path / 'cache'
    shared.mkdir()
    os.chmod(shared, 0o777)
    path = jit_cache.private_dir(shared)
    assert path != shared and path.parent == tmp_path
    assert path.name.startswith('cache-') and _mode(path) == 0o700
    assert os.lstat(path).st_uid == os.getuid()
    assert _mode(shared) == 0o777                      # left alone


def test_symlink_is_not_followed(tmp_path):
    elsewhere = tmp_path / 'elsewhere'
    elsewhere.mkdir(mode=0o700)
    link = tmp_path / 'cache'
    link.symlink_to(elsewhere)
    path = jit_cache.private_dir(link)
    assert path not in (link, elsewhere) and _mode(path) == 0o700


@pytest.mark.skipif(os.getuid() != 0, reason='needs root to give a directory away')
def test_directory_of_another_user_is_not_used(tmp_path):
    theirs = tmp_path / 'cache'
    theirs.mkdir(mode=0o700)
    os.chown(theirs, 4242, 4242)
    path = jit_cache.private_dir(theirs)
    assert path != theirs and os.lstat(path).st_uid == os.getuid()


def test_read_only_home_falls_back_to_a_private_temporary_directory(tmp_path, monkeypatch):
    blocker = tmp_path / 'not_a_dir'
    blocker.write_text('')                         # XDG_CACHE_HOME under a file: unusable
    monkeypatch.setenv('XDG_CACHE_HOME', str(blocker / 'cache'))
    tmp = tmp_path / 'tmp'
    tmp.mkdir()
    monkeypatch.setattr(tempfile, 'gettempdir', lambda: str(tmp))
    # Someone else got there first with an open directory of the predictable name.
    squatted = tmp / f'swg_actuator-numba-{os.getuid()}'
    squatted.mkdir()
    os.chmod(squatted, 0o777)
    path = jit_cache.cache_dir()
    assert path.parent != squatted and path.parent.parent == tmp
    assert _mode(path.parent) == 0o700 and os.lstat(path.parent).st_uid == os.getuid()
    assert path.name == jit_cache._digest() and path.is_dir()
    # With the name free, the predictable per-user directory is made private and used.
    os.chmod(squatted, 0o700)
    assert jit_cache.cache_dir().parent == squatted


COPY_SCRIPT = r'''
import json, swg_actuator
from swg_actuator import jit_warm
from swg_actuator.model import dynamics
jit_warm.warm(only=('gear',))
st = dynamics.advance.stats
print(json.dumps({'file': swg_actuator.__file__, 'hits': sum(st.cache_hits.values()),
                  'misses': sum(st.cache_misses.values())}))
'''


def _gear_kernel_stats(pythonpath, cwd):
    env = {k: v for k, v in os.environ.items() if k != 'NUMBA_CACHE_DIR'}
    env['PYTHONPATH'] = str(pythonpath)
    proc = subprocess.run([sys.executable, '-c', COPY_SCRIPT], env=env, cwd=cwd,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_another_copy_of_the_same_kernels_loads_them_from_the_cache(tmp_path):
    # A copy elsewhere (as a clone or colcon's install is): same kernel version,
    # another absolute path; numba's own locator would file it apart and compile.
    here = _gear_kernel_stats(PACKAGE.parent, tmp_path)     # compiles once if need be
    copy = tmp_path / 'elsewhere'
    shutil.copytree(PACKAGE, copy / 'swg_actuator',
                    ignore=shutil.ignore_patterns('__pycache__'))
    there = _gear_kernel_stats(copy, tmp_path)
    assert Path(there['file']).parent == copy / 'swg_actuator', there
    assert there['hits'] >= 1 and there['misses'] == 0, (here, there)


@pytest.mark.skipif(bool(os.environ.get('NUMBA_CACHE_DIR')),
                    reason="a user's NUMBA_CACHE_DIR keeps numba's own locator")
def test_kernels_are_filed_by_their_path_in_the_package():
    from numba.core import caching
    from swg_actuator.model import dynamics
    jit_cache.configure()
    ours = caching.CacheImpl._locator_classes[0]
    loc = ours.from_function(dynamics.advance.py_func, dynamics.__file__)
    assert Path(loc.get_cache_path()) == jit_cache.cache_dir() / 'model'

    def not_ours():
        pass
    assert ours.from_function(not_ours, __file__) is None      # numba's locators decide
