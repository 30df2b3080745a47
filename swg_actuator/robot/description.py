"""Robot description in: a URDF (or xacro) with a ``<ros2_control>`` tag → a RobotSpec.

:func:`load_robot_description` takes what ros2_control and robot_state_publisher take,
the ``robot_description`` XML text, or a file (``.urdf``, or ``.xacro`` / ``.urdf.xacro``
expanded with the ``xacro`` package).  The URDF proper (joints, their types, the
ROS 1 style ``<transmission>``) is read with urdf_parser_py; the ``<ros2_control>`` tags,
which urdf_parser_py does not know, are read from the same document with lxml, tag
for tag as ros2_control's ``hardware_interface/component_parser.cpp`` reads them::

    <ros2_control name="SwgArm" type="system">
      <hardware><plugin>…</plugin><param name="…">…</param></hardware>
      <joint name="joint_1">
        <command_interface name="position"/>            (position, velocity, effort)
        <state_interface name="position"/>              (position, velocity, effort)
        <param name="preset">csf_32_100</param>
        <param name="gear.stiffness">1.2e5</param>      (any gear.* / drive.* name)
      </joint>
      <transmission name="…">
        <plugin>transmission_interface/SimpleTransmission</plugin>
        <actuator name="…" role="actuator1"/>
        <joint name="joint_1" role="joint1">
          <mechanical_reduction>100</mechanical_reduction>
        </joint>
      </transmission>
    </ros2_control>

One :class:`~swg_actuator.robot.spec.JointSpec` per ``<joint>`` of every
``<ros2_control type="system">`` tag, in document order.  A joint's values are,
later entries winning:

1. the preset named by its ``<param name="preset">``, else by the hardware's
   ``<param name="swg_preset">`` (:func:`swg_actuator.model.catalog.preset_values`);
2. its ``<param>`` entries named as a gear or drive parameter (text parsed as the
   schema's type);
3. ``gear.ratio`` = the transmission's reduction n, unless a ``gear.ratio`` param is
   given.  n is what ros2_control's SimpleTransmission uses: the joint-side
   ``<mechanical_reduction>`` (its loader passes ``joints[0].mechanical_reduction``;
   θ_actuator = n·θ_joint, τ_joint = n·τ_actuator, so n = gear.ratio i = θ_m/θ_o),
   or the ROS 1 style actuator ``<mechanicalReduction>``, which means the same n.

A joint with no preset is refused (the schema defaults are the article's gear, not
a guess at the robot's); so is anything else ros2_control or the drive could not
serve.  Every refusal is a :class:`RobotDescriptionError`, one line naming the
source (file or ``robot_description``), the ``<ros2_control>`` tag, the joint and
the offending tag.
"""

from contextlib import contextmanager
import os
import re
from typing import Any, Dict, List, Mapping, Optional, Tuple

from lxml import etree

from swg_actuator.control.drive import DRIVE_SCHEMA, INTERFACES
from swg_actuator.model.catalog import preset_names, preset_values
from swg_actuator.model.parameters import GEAR_SCHEMA
from swg_actuator.robot.spec import (JointSpec, RobotSpec, STATE_INTERFACES,
                                     validate_joint)
from swg_actuator.schema import ParameterError

__all__ = ['RobotDescriptionError', 'load_robot_description', 'ROS2_CONTROL_JOINT_PARAMS',
           'PRESET_PARAM', 'HARDWARE_PRESET_PARAM', 'SIMPLE_TRANSMISSION']

#: Joint ``<param>`` names that belong to ros2_control plugins, not to the gear: accepted
#: and not simulated (TopicBasedSystem and mock_components read ``mimic`` and
#: ``multiplier``; mock_components reads ``offset``).
ROS2_CONTROL_JOINT_PARAMS = ('mimic', 'multiplier', 'offset')
#: Joint ``<param>`` naming the joint's gear preset.
PRESET_PARAM = 'preset'
#: Hardware ``<param>`` naming the preset of every joint that names none.
HARDWARE_PRESET_PARAM = 'swg_preset'
#: The one transmission type the gear model stands for (one joint, one actuator).
SIMPLE_TRANSMISSION = 'transmission_interface/SimpleTransmission'

_TEXT_SOURCE = 'robot_description'
_URDF_REVOLUTE = ('revolute', 'continuous')


class RobotDescriptionError(ValueError):
    """A robot description was refused; the one-line message names source, tag and joint."""


def load_robot_description(text_or_path: str,
                           mappings: Optional[Mapping[str, str]] = None) -> RobotSpec:
    """Return the RobotSpec of a URDF's ``<ros2_control>`` joints.

    Parameters
    ----------
    text_or_path : str
        URDF XML text (starts with ``<``, as the ``robot_description`` parameter), or
        the path of a ``.urdf`` file or a ``.xacro`` file to expand.
    mappings : mapping of str to str, optional
        xacro arguments (``name:=value`` on the xacro command line); only for
        ``.xacro`` files.

    Returns
    -------
    RobotSpec
        One joint per ``<joint>`` of the ``<ros2_control type="system">`` tags, in
        document order; ``source`` is the path or ``robot_description``.

    Raises
    ------
    RobotDescriptionError
        Missing file, malformed XML, failed xacro expansion, no ``<ros2_control>``
        system tag or no joints in it, a joint that is not a revolute or continuous
        URDF joint, no preset, an unknown preset or parameter, a refused value, an
        interface the drive cannot serve, a transmission other than a simple one.
    """
    text, source = _read(text_or_path, mappings)
    root = _parse_xml(text, source)
    urdf = _parse_urdf(root, source)
    tags = root.findall('ros2_control')
    if not tags:
        raise RobotDescriptionError(
            f'{source}: no <ros2_control> tag: add <ros2_control name="…" type="system"> '
            'with the joints to simulate')
    systems = [t for t in tags if t.get('type') == 'system']
    if not systems:
        kinds = ', '.join(repr(t.get('type')) for t in tags)
        raise RobotDescriptionError(
            f'{source}: no <ros2_control type="system"> tag (types found: {kinds}): '
            'the simulator stands in for a system hardware component')
    ratios = _urdf_transmissions(urdf, source)
    # A ros2_control style transmission outside <ros2_control> (ros2_control reads
    # only those inside): taken as the joint's all the same, not silently dropped.
    loose = [t for t in root.findall('transmission') if t.find('plugin') is not None]
    joints: List[JointSpec] = []
    hardware: Dict[str, str] = {}
    for tag in systems:
        reader = _Ros2ControlTag(tag, source, urdf, ratios, loose)
        if not hardware:
            hardware = reader.hardware
        joints += reader.joints()
    try:
        return RobotSpec(name=urdf.name or '', joints=tuple(joints), source=source,
                         hardware=hardware)
    except ParameterError as exc:
        raise RobotDescriptionError(f'{source}: <ros2_control>: {exc}') from None


# -- input ------------------------------------------------------------------------------

def _read(text_or_path: str, mappings) -> Tuple[str, str]:
    """Return (URDF text, source name for messages)."""
    if not isinstance(text_or_path, str) or not text_or_path.strip():
        raise RobotDescriptionError(
            f'robot description = {text_or_path!r} refused: give URDF XML text or the path '
            'of a .urdf or .xacro file')
    if text_or_path.lstrip().startswith('<'):
        if mappings:
            raise RobotDescriptionError(
                f'{_TEXT_SOURCE}: xacro arguments {dict(mappings)!r} refused: they apply to a '
                '.xacro file, and this is URDF text')
        return text_or_path, _TEXT_SOURCE
    path = text_or_path
    if not os.path.isfile(path):
        raise RobotDescriptionError(f'{path}: no such file (robot description: a .urdf or '
                                    '.xacro path, or URDF XML text)')
    if path.endswith('.xacro'):
        return _expand_xacro(path, mappings), path
    if mappings:
        raise RobotDescriptionError(f'{path}: xacro arguments {dict(mappings)!r} refused: '
                                    'the file is not a .xacro file')
    try:
        with open(path, encoding='utf-8') as f:
            return f.read(), path
    except (OSError, UnicodeDecodeError) as exc:
        raise RobotDescriptionError(f'{path}: cannot be read: {_one_line(exc)}') from None


def _expand_xacro(path: str, mappings) -> str:
    import xacro  # only xacro files need it
    try:
        doc = xacro.process_file(path, mappings=dict(mappings or {}))
    except Exception as exc:  # xacro raises XacroException, ExpatError, NameError, ...
        raise RobotDescriptionError(f'{path}: xacro expansion failed: {_one_line(exc)}') \
            from None
    return doc.toxml()


def _parse_xml(text: str, source: str):
    try:
        root = etree.fromstring(text.encode('utf-8'),
                                etree.XMLParser(remove_comments=True, resolve_entities=False))
    except etree.XMLSyntaxError as exc:
        raise RobotDescriptionError(f'{source}: malformed XML: {_one_line(exc)}') from None
    if root.tag != 'robot':
        raise RobotDescriptionError(f'{source}: root element <{root.tag}> refused: a URDF '
                                    'has <robot> at its root')
    return root


@contextmanager
def _collect_urdf_warnings(sink: List[str]):
    # urdf_parser_py reports tags it does not know through a module-level hook
    # (stderr by default); collect them instead of printing at every start.
    from urdf_parser_py.xml_reflection import core
    saved = core.on_error
    core.on_error = sink.append
    try:
        yield
    finally:
        core.on_error = saved


def _parse_urdf(root, source: str):
    """Parse the URDF proper with urdf_parser_py, without what it cannot read."""
    from urdf_parser_py.urdf import URDF
    plain = etree.fromstring(etree.tostring(root))
    for tag in plain.findall('ros2_control'):
        plain.remove(tag)
    # A top-level ros2_control style transmission (<plugin>, joint without
    # <hardwareInterface>) makes urdf_parser_py's duck-typed transmission parser raise.
    for tag in plain.findall('transmission'):
        if tag.find('plugin') is not None:
            plain.remove(tag)
    warnings: List[str] = []
    try:
        with _collect_urdf_warnings(warnings):
            return URDF.from_xml_string(etree.tostring(plain))
    except Exception as exc:  # ParseError, AssertionError, ValueError from the reflection
        raise RobotDescriptionError(f'{source}: URDF refused by urdf_parser_py: '
                                    f'{_one_line(exc)}') from None


def _urdf_transmissions(urdf, source: str) -> Dict[str, Tuple[float, str]]:
    """Joint name → (reduction, where) of the ROS 1 style transmissions."""
    out: Dict[str, Tuple[float, str]] = {}
    for t in urdf.transmissions:
        joints = getattr(t, 'joints', None)
        if joints is None:  # PR2 style transmissions carry no ros_control reduction
            continue
        where = f'<transmission name="{t.name}">'
        ttype = (t.type or '').strip()
        for j in joints:
            if ttype != SIMPLE_TRANSMISSION or len(joints) != 1 or len(t.actuators) != 1:
                out[j.name] = (float('nan'), f'{where} of type {ttype!r} with '
                               f'{len(joints)} joint(s) and {len(t.actuators)} actuator(s)')
                continue
            n = t.actuators[0].mechanicalReduction
            out[j.name] = (1.0 if n is None else float(n), where)
    return out


# -- the <ros2_control> tag ----------------------------------------------------------------

class _Ros2ControlTag:
    """Reader of one ``<ros2_control>`` element (names as in component_parser.cpp)."""

    def __init__(self, tag, source: str, urdf, urdf_ratios, loose_transmissions=()):
        self.tag = tag
        self.source = source
        self.urdf = urdf
        self.urdf_ratios = urdf_ratios
        self.where = f'<ros2_control name="{tag.get("name", "")}">'
        hw = tag.find('hardware')
        self.hardware: Dict[str, str] = {}
        if hw is not None:
            plugin = hw.find('plugin')
            self.hardware['plugin'] = (plugin.text or '').strip() if plugin is not None else ''
            for p in hw.findall('param'):
                self.hardware[p.get('name', '')] = (p.text or '').strip()
        self.ratios = self._transmissions(list(loose_transmissions)
                                          + tag.findall('transmission'))

    def _fail(self, what: str, joint: str = ''):
        at = f' joint {joint}' if joint else ''
        raise RobotDescriptionError(f'{self.source}: {self.where}{at}: {what}')

    def joints(self) -> List[JointSpec]:
        elements = self.tag.findall('joint')
        if not elements:
            self._fail('no <joint> in the tag: add one <joint name="…"> per simulated joint')
        return [self._joint(e) for e in elements]

    def _joint(self, e) -> JointSpec:
        name = e.get('name')
        if not name:
            self._fail('<joint> without a name attribute')
        urdf_joint = self.urdf.joint_map.get(name)
        if urdf_joint is None:
            known = ', '.join(j.name for j in self.urdf.joints
                              if j.type in _URDF_REVOLUTE) or 'none'
            self._fail(f'not a <joint> of the URDF (revolute/continuous joints: {known})', name)
        if urdf_joint.type not in _URDF_REVOLUTE:
            self._fail(f'URDF type {urdf_joint.type!r} refused: a strain-wave gear drives a '
                       'revolute or continuous joint', name)
        commands = self._interfaces(e, 'command_interface', INTERFACES, name)
        if not commands:
            self._fail(f'no <command_interface>: declare one of {", ".join(INTERFACES)}', name)
        states = self._interfaces(e, 'state_interface', STATE_INTERFACES, name)
        preset, values = self._values(e, name)
        try:
            full = validate_joint(values, joint=name)
            return JointSpec(name, full, commands, states or STATE_INTERFACES, preset)
        except ParameterError as exc:
            self._fail(_strip_joint(str(exc), name), name)

    def _interfaces(self, e, tag: str, allowed, joint: str) -> Tuple[str, ...]:
        names = []
        for i in e.findall(tag):
            n = i.get('name', '')
            if n not in allowed:
                self._fail(f'<{tag} name="{n}"> refused: the drive serves '
                           f'{", ".join(allowed)}', joint)
            if n in names:
                self._fail(f'<{tag} name="{n}"> declared twice', joint)
            names.append(n)
        return tuple(names)

    def _values(self, e, joint: str) -> Tuple[str, Dict[str, Any]]:
        params = {}
        for p in e.findall('param'):
            pname = p.get('name')
            if not pname:
                self._fail('<param> without a name attribute', joint)
            params[pname] = (p.text or '').strip()
        preset = params.pop(PRESET_PARAM, '') or self.hardware.get(HARDWARE_PRESET_PARAM, '')
        if not preset:
            self._fail(f'has no gear data: add <param name="{PRESET_PARAM}"> (one of '
                       f'{", ".join(preset_names())}) to the joint, or <param '
                       f'name="{HARDWARE_PRESET_PARAM}"> to <hardware>', joint)
        try:
            values = preset_values(preset)
        except KeyError as exc:
            self._fail(f'<param name="{PRESET_PARAM}">: {exc.args[0]}', joint)
        for pname, text in params.items():
            if pname in ROS2_CONTROL_JOINT_PARAMS:
                continue
            values[pname] = self._convert(pname, text, joint)
        if 'gear.ratio' not in params:
            ratio = self._ratio(joint)
            if ratio is not None:
                values['gear.ratio'] = ratio
        return preset, values

    def _convert(self, pname: str, text: str, joint: str) -> Any:
        """Parse a <param> text as its schema type (unknown names pass to validation)."""
        schema = GEAR_SCHEMA if pname in GEAR_SCHEMA else (
            DRIVE_SCHEMA if pname in DRIVE_SCHEMA else None)
        if schema is None:
            return text  # validate_joint refuses it, with the closest names
        kind = schema[pname].kind
        try:
            if kind == 'double':
                return float(text)
            if kind == 'integer':
                number = float(text)
                return int(number) if number.is_integer() else number
            if kind == 'bool':
                return {'true': True, 'false': False}[text.lower()]
        except (ValueError, KeyError):
            self._fail(f'<param name="{pname}"> = {text!r} refused: not a {kind}', joint)
        return text

    # -- transmissions ------------------------------------------------------------------
    def _transmissions(self, elements) -> Dict[str, Tuple[float, str]]:
        """Joint name → (reduction n, where) of ros2_control style transmissions."""
        out: Dict[str, Tuple[float, str]] = {}
        for t in elements:
            where = f'<transmission name="{t.get("name", "")}">'
            plugin = t.find('plugin')
            ttype = (plugin.text or '').strip() if plugin is not None else ''
            joints, actuators = t.findall('joint'), t.findall('actuator')
            for j in joints:
                jname = j.get('name', '')
                if ttype != SIMPLE_TRANSMISSION or len(joints) != 1 or len(actuators) != 1:
                    out[jname] = (float('nan'), f'{where} of type {ttype!r} with '
                                  f'{len(joints)} joint(s) and {len(actuators)} actuator(s)')
                    continue
                n = self._reduction(j, where, jname)
                a = self._reduction(actuators[0], where, jname)
                if a is not None and a != 1.0:
                    # SimpleTransmissionLoader builds SimpleTransmission(joints[0].
                    # mechanical_reduction): an actuator-side value would be silently
                    # ignored by ros2_control while this simulator used it.
                    self._fail(f'{where}: actuator <mechanical_reduction> = {a:g} refused: '
                               'ros2_control\'s SimpleTransmission reads the joint\'s; put '
                               'the reduction on the <joint>', jname)
                out[jname] = (1.0 if n is None else n, where)
        return out

    def _reduction(self, element, where: str, joint: str) -> Optional[float]:
        r = element.find('mechanical_reduction')
        if r is None:
            return None
        try:
            return float((r.text or '').strip())
        except ValueError:
            self._fail(f'{where}: <mechanical_reduction> = {r.text!r} refused: not a number',
                       joint)

    def _ratio(self, joint: str) -> Optional[float]:
        found = [v for v in (self.ratios.get(joint), self.urdf_ratios.get(joint)) if v]
        for n, where in found:
            if n != n:  # NaN marks a transmission the gear model does not stand for
                self._fail(f'{where} refused: only {SIMPLE_TRANSMISSION} with one joint and '
                           'one actuator', joint)
        if len(found) == 2 and found[0][0] != found[1][0]:
            self._fail(f'{found[0][1]} (reduction {found[0][0]:g}) and {found[1][1]} '
                       f'(reduction {found[1][0]:g}) disagree', joint)
        return found[0][0] if found else None


def _strip_joint(message: str, joint: str) -> str:
    prefix = f'joint {joint}: '
    return message[len(prefix):] if message.startswith(prefix) else message


def _one_line(exc: BaseException) -> str:
    return re.sub(r'\s+', ' ', str(exc)).strip() or type(exc).__name__
