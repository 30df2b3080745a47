"""Live physics parameter changes of sim_node: which joint they are for, checked, applied.

In the single-gear layout the physics parameters are the gear schema's own names
(``gear.stiffness``); in the robot layout every joint has its own copy under its name
(``joint_1.gear.stiffness``, ``joint_1.drive.velocity_bandwidth``).  A change is
checked once, in the on-set callback, against the period the gear must stay
steppable at, and applied to the simulator after it was accepted (the simulator
re-maps the state so no energy is injected).  No ROS import.
"""

from typing import Any, Dict, Mapping, Optional

from swg_actuator.model import parameters as gear_parameters
from swg_actuator.model.parameters import GEAR_SCHEMA
from swg_actuator.robot.spec import RobotSpec, split_by_joint

__all__ = ['LiveParameters']


class LiveParameters:
    """Route accepted parameter changes to the simulator of one layout.

    Parameters
    ----------
    robot : RobotSpec, optional
        The robot layout's robot; None for the single gear.
    """

    def __init__(self, robot: Optional[RobotSpec] = None):
        self.robot = robot

    def groups(self, changes: Mapping[str, Any]) -> Dict[Optional[int], Dict[str, Any]]:
        """Return the physics part of ``changes``: {joint index or None: {name: value}}."""
        if self.robot is None:
            gear = {n: x for n, x in changes.items() if n in GEAR_SCHEMA}
            return {None: gear} if gear else {}
        return split_by_joint(self.robot, changes)

    def check(self, sim, changes: Mapping[str, Any], values: Mapping[str, Any],
              dt: float) -> None:
        """Raise ParameterError if the physics in ``changes`` cannot be taken at period ``dt``.

        ``sim`` is the simulator (None before it exists: the start-up values of a
        robot were checked by its description).
        """
        for joint, group in self.groups(changes).items():
            if joint is None:
                gear_parameters.validate(group, base={n: values[n] for n in GEAR_SCHEMA.names()},
                                         dt=dt)
            elif sim is not None:
                sim.check_parameters(joint, group, dt=dt)

    def apply(self, sim, changes: Mapping[str, Any]) -> bool:
        """Apply the physics in accepted ``changes`` to ``sim``; return True if any."""
        groups = self.groups(changes)
        for joint, group in groups.items():
            if joint is None:
                sim.set_parameters(group)
            else:
                sim.set_parameters(joint, group)
        return bool(groups)
