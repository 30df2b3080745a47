"""ros2msg schema text and type hashes for MCAP channels, built from installed .msg files.

The text is the one rosbag2 (Jazzy, ``rosbag2_storage_mcap``) writes: the root ``.msg``
verbatim, then every dependency once, depth first in sorted order, each preceded by a
line of 80 ``=`` and a ``MSG: pkg/Type`` header.
"""

import functools
import importlib
import json
import os
from pathlib import Path
import re
import sys
import sysconfig

__all__ = ['message_definition', 'type_description_hash', 'find_interface_file',
           'SchemaError', 'PRIMITIVE_TYPES']

PRIMITIVE_TYPES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring',
})
_DELIMITER = '=' * 80 + '\n'
_FIELD_TYPE = re.compile(r'^\s*([a-zA-Z0-9_/]+)')


class SchemaError(LookupError):
    """A message type whose definition cannot be found."""


def _prefixes():
    """Install prefixes to search: AMENT_PREFIX_PATH, then this interpreter's prefixes."""
    seen = []
    for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if p:
            seen.append(Path(p))
    # the ros-* wheels install share/<pkg>/msg into the venv's data prefix
    seen += [Path(sysconfig.get_paths()['data']), Path(sys.prefix), Path(sys.base_prefix)]
    out = []
    for p in seen:
        if p not in out:
            out.append(p)
    return out


def _split(type_name):
    parts = type_name.split('/')
    if len(parts) == 3:
        return parts[0], parts[1], parts[2]
    if len(parts) == 2:
        return parts[0], 'msg', parts[1]
    raise SchemaError(f'not a ROS type name: {type_name!r} (want pkg/msg/Type)')


def find_interface_file(type_name, ext='msg'):
    """Path of ``share/<pkg>/<kind>/<Type>.<ext>`` for ``pkg/msg/Type`` or None."""
    pkg, kind, name = _split(type_name)
    for prefix in _prefixes():
        f = prefix / 'share' / pkg / kind / f'{name}.{ext}'
        if f.is_file():
            return f
    return None


def _dependencies(text, package):
    """Non-primitive field types of a .msg text as ``pkg/Type`` (sorted, unique)."""
    deps = set()
    for line in text.splitlines():
        line = line.split('#', 1)[0]
        m = _FIELD_TYPE.match(line)
        if not m or not line.strip():
            continue
        base = m.group(1)
        if base in PRIMITIVE_TYPES:
            continue
        deps.add(base if '/' in base else f'{package}/{base}')
    return sorted(deps)


_IDL_TO_MSG = {
    'double': 'float64', 'float': 'float32', 'boolean': 'bool', 'octet': 'byte',
    'long': 'int32', 'unsigned long': 'uint32', 'long long': 'int64',
    'unsigned long long': 'uint64', 'short': 'int16', 'unsigned short': 'uint16',
}


def _idl_field(t):
    """Translate a rosidl Python ``_fields_and_field_types`` type to .msg syntax."""
    m = re.fullmatch(r'sequence<(.+?)(?:, (\d+))?>', t)
    if m:
        return _idl_field(m.group(1)) + (f'[<={m.group(2)}]' if m.group(2) else '[]')
    m = re.fullmatch(r'(.+)\[(\d+)\]', t)
    if m:
        return _idl_field(m.group(1)) + f'[{m.group(2)}]'
    m = re.fullmatch(r'(w?string)<(\d+)>', t)
    if m:
        return f'{m.group(1)}<={m.group(2)}'
    return _IDL_TO_MSG.get(t, t)


def _text_from_class(pkg, name):
    """Reconstruct a .msg text from the generated Python class.

    Comments and constants are lost; used only when no .msg file is installed.
    """
    try:
        cls = getattr(importlib.import_module(f'{pkg}.msg'), name)
    except (ImportError, AttributeError) as exc:
        raise SchemaError(f'no .msg file and no Python class for {pkg}/msg/{name}') from exc
    lines = [f'{_idl_field(t)} {f}' for f, t in cls.get_fields_and_field_types().items()]
    return '\n'.join(lines) + '\n'


@functools.lru_cache(maxsize=None)
def _text(pkg, name):
    f = find_interface_file(f'{pkg}/msg/{name}')
    if f is not None:
        return f.read_text(encoding='utf-8')
    return _text_from_class(pkg, name)


@functools.lru_cache(maxsize=None)
def message_definition(type_name):
    r"""Return the full ros2msg schema text of ``pkg/msg/Type`` as rosbag2 writes it.

    Parameters
    ----------
    type_name : str
        e.g. ``'sensor_msgs/msg/JointState'``.

    Returns
    -------
    str
        Root definition followed by its dependencies (see the module docstring).

    Raises
    ------
    SchemaError
        If the type (or one of its dependencies) is not installed.

    Examples
    --------
    >>> message_definition('std_msgs/msg/Float64').splitlines()[-1]
    'float64 data'
    """
    pkg, _, name = _split(type_name)
    seen = set()

    def append(pkg_, name_, depth):
        if depth <= 0:
            raise SchemaError(f'message definition of {type_name} nests too deeply')
        text = _text(pkg_, name_)
        out = text
        for dep in _dependencies(text, pkg_):
            if dep in seen:
                continue
            seen.add(dep)
            dpkg, dname = dep.split('/')
            out += '\n' + _DELIMITER + f'MSG: {dep}\n' + append(dpkg, dname, depth - 1)
        return out

    return append(pkg, name, 50)


@functools.lru_cache(maxsize=None)
def type_description_hash(type_name):
    """``RIHS01_…`` type hash from the installed ``<Type>.json``, '' if unavailable."""
    f = find_interface_file(type_name, 'json')
    if f is None:
        return ''
    try:
        hashes = json.loads(f.read_text(encoding='utf-8')).get('type_hashes', [])
    except (OSError, ValueError):
        return ''
    for h in hashes:
        if h.get('type_name') == type_name:
            return h.get('hash_string', '')
    return ''
