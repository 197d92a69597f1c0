"""The Panda hand alone on a four-axis gantry: the cheap robot of Q-network training.

Self-supervised Q-learning needs thousands of grasps and pushes; with the full arm every one
costs IK, trajectory optimisation and seconds of seven-joint simulation. The gantry hand is
the same hand, fingers, pads, gains and contact model (taken from the converted Panda URDF),
carried by prismatic x, y, z joints and a revolute yaw joint whose frame *is* the tool-centre
point pointing down: its joint values are the TCP's (x, y, z, yaw) directly, so a top-down
action needs no IK at all. How often it agrees with the full arm is measured
(`benchmarks/bench_qnet.py --agreement`), not assumed.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tamp_rearr.assets.panda import FINGER_BODIES, FINGER_JOINTS, HAND_BODY, TCP_OFFSET, panda_files

GANTRY_JOINTS = ("gantry_x", "gantry_y", "gantry_z", "gantry_yaw")
HAND_LINKS = (HAND_BODY, "panda_hand_tcp") + FINGER_BODIES
HAND_JOINTS = ("panda_hand_tcp_joint",) + FINGER_JOINTS
# Rest pose (TCP x, y, z, yaw): beside the table, high, out of the camera's view.
HAND_REST = np.array([-0.2, 0.7, 0.45, 0.0])
CARRIAGE_MASS = 0.5  # kg per gantry carriage (they carry no geometry)
HAND_URDF_VERSION = 1


@dataclass(frozen=True)
class GantryGains:
    """PD gains of the gantry axes; the fingers keep the Panda's (`PandaGains`)."""

    linear_kp: float = 2.0e4  # N/m: 1 cm of tracking error pushes with 200 N
    linear_kd: float = 8.0e2
    linear_effort: float = 300.0
    yaw_kp: float = 100.0
    yaw_kd: float = 3.0
    yaw_effort: float = 30.0


def _carriage(robot, name: str) -> None:
    link = ET.SubElement(robot, "link", name=name)
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(inertial, "mass", value=str(CARRIAGE_MASS))
    ET.SubElement(inertial, "inertia", ixx="1e-3", ixy="0", ixz="0", iyy="1e-3", iyz="0", izz="1e-3")


def _joint(robot, name, kind, parent, child, axis, lower, upper, effort) -> None:
    joint = ET.SubElement(robot, "joint", name=name, type=kind)
    ET.SubElement(joint, "parent", link=parent)
    ET.SubElement(joint, "child", link=child)
    ET.SubElement(joint, "axis", xyz=axis)
    ET.SubElement(joint, "limit", lower=str(lower), upper=str(upper), effort=str(effort), velocity="2.0")


def hand_urdf() -> Path:
    """The gantry-hand URDF, written beside the converted Panda (it shares its meshes)."""
    panda = panda_files()
    out = panda.urdf.with_name(f"gantry_hand_v{HAND_URDF_VERSION}.urdf")
    if out.is_file():
        return out
    source = ET.parse(panda.urdf).getroot()
    robot = ET.Element("robot", name="panda_gantry_hand")
    ET.SubElement(robot, "link", name="gantry_base")
    chain = ["gantry_base", "gantry_x_link", "gantry_y_link", "gantry_z_link", "gantry_yaw_link"]
    for link in chain[1:]:
        _carriage(robot, link)
    for (name, kind, axis, lower, upper), parent, child in zip(
            (("gantry_x", "prismatic", "1 0 0", -1.0, 1.5), ("gantry_y", "prismatic", "0 1 0", -1.0, 1.0),
             ("gantry_z", "prismatic", "0 0 1", -0.05, 1.0), ("gantry_yaw", "revolute", "0 0 1", -7.0, 7.0)),
            chain[:-1], chain[1:]):
        _joint(robot, name, kind, parent, child, axis, lower, upper, 500)
    # The hand hangs from the yaw carriage pointing down, its TCP at the carriage's origin.
    mount = ET.SubElement(robot, "joint", name="gantry_hand_mount", type="fixed")
    ET.SubElement(mount, "parent", link="gantry_yaw_link")
    ET.SubElement(mount, "child", link=HAND_BODY)
    ET.SubElement(mount, "origin", xyz=f"0 0 {TCP_OFFSET}", rpy=f"{np.pi} 0 0")
    for element in source:
        if (element.tag == "link" and element.get("name") in HAND_LINKS) or (
                element.tag == "joint" and element.get("name") in HAND_JOINTS):
            robot.append(element)
    tmp = out.with_suffix(f".tmp{os.getpid()}")  # one per process: workers may build it at once
    ET.ElementTree(robot).write(tmp)
    os.replace(tmp, out)
    return out


def add_gantry_hand(plant, gains: GantryGains = GantryGains()):
    """Parse the gantry hand into `plant`, weld its base to the world, add PD actuators on
    the four gantry axes and the two fingers; call before Finalize()."""
    from pydrake.multibody.tree import PdControllerGains

    from tamp_rearr.assets.object_folder import make_parser
    from tamp_rearr.assets.panda import PandaGains

    fingers = PandaGains()
    (model,) = make_parser(plant).AddModels(str(hand_urdf()))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("gantry_base", model))
    for name in GANTRY_JOINTS + FINGER_JOINTS:
        joint = plant.GetJointByName(name, model)
        if name in FINGER_JOINTS:
            kp, kd, effort = fingers.finger_kp, fingers.finger_kd, fingers.finger_effort
        elif name == "gantry_yaw":
            kp, kd, effort = gains.yaw_kp, gains.yaw_kd, gains.yaw_effort
        else:
            kp, kd, effort = gains.linear_kp, gains.linear_kd, gains.linear_effort
        plant.AddJointActuator(f"{name}_act", joint, effort).set_controller_gains(PdControllerGains(p=kp, d=kd))
    return model
