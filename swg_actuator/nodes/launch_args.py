"""Launch arguments of ``launch/swg_loop.launch.py``, checked without launch installed.

The launch file only wires: it asks :func:`preset_files` for the params files of
``preset:=`` (a misspelt preset is refused, listing the presets, instead of running
schema defaults) and :func:`analyzer_parameters` for ``record:=`` and ``bag_dir:=``.
No ROS import, so the rules are tested here although ``launch`` is not installable.
"""

import difflib
import os
from pathlib import Path
from typing import Dict, List, Tuple

from swg_actuator.bag.writer import default_bag_path

__all__ = ['available_presets', 'preset_files', 'parse_bool', 'analyzer_parameters']

_TRUE = ('true', 'yes', 'on', '1')
_FALSE = ('false', 'no', 'off', '0')


def available_presets(config_dir) -> List[str]:
    """Return the presets: ``<p>.yaml`` files that have a ``controller_<p>.yaml`` beside them."""
    d = Path(config_dir)
    return sorted(f.stem for f in d.glob('*.yaml')
                  if not f.stem.startswith('controller') and
                  (d / f'controller_{f.stem}.yaml').is_file())


def preset_files(config_dir, preset: str) -> Tuple[str, str]:
    """Return the gear and controller params files of ``preset``.

    Raises
    ------
    ValueError
        ``preset`` is not one of :func:`available_presets` (the message lists them and
        the closest names).
    """
    presets = available_presets(config_dir)
    if preset not in presets:
        close = difflib.get_close_matches(preset, presets, n=2)
        hint = f'; did you mean {", ".join(close)}?' if close else ''
        raise ValueError(f'preset = {preset!r} refused: no such preset in {config_dir}, '
                         f'allowed one of {", ".join(presets)}{hint}')
    d = Path(config_dir)
    return str(d / f'{preset}.yaml'), str(d / f'controller_{preset}.yaml')


def parse_bool(name: str, text: str) -> bool:
    """Return a launch argument's boolean (true/false, yes/no, on/off, 1/0).

    Examples
    --------
    >>> parse_bool('record', 'False'), parse_bool('record', '1')
    (False, True)
    """
    t = str(text).strip().lower()
    if t in _TRUE:
        return True
    if t in _FALSE:
        return False
    raise ValueError(f'{name} = {text!r} refused: must be true or false')


def analyzer_parameters(record: str, bag_dir: str) -> Dict[str, object]:
    """Return analyzer_node's ``record`` and ``bag_path`` for ``record:=`` and ``bag_dir:=``.

    ``bag_dir`` is the directory the bag goes into (as ``rosbag2_<date-time>``, like
    ``ros2 bag record``); '' leaves analyzer_node's default, ``./swg_bags``.

    Examples
    --------
    >>> analyzer_parameters('false', '')
    {'record': False}
    >>> analyzer_parameters('true', '/data/bags')['bag_path'].startswith('/data/bags/rosbag2_')
    True
    """
    params: Dict[str, object] = {'record': parse_bool('record', record)}
    if params['record'] and bag_dir.strip():
        params['bag_path'] = default_bag_path(root=os.path.expanduser(bag_dir.strip()))
    return params
