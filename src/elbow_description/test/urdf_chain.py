"""The URDF's forward chain, composed here from the XML alone (for the tests): no ROS, no
elbow code, only the URDF conventions (origin: xyz, then rpy = Rz(yaw) Ry(pitch) Rx(roll);
revolute/continuous: rotation about axis by q; prismatic: translation along axis by q)."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np


def rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def axis_angle(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def transform(rotation=np.eye(3), translation=(0.0, 0.0, 0.0)):
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = rotation, translation
    return t


def numbers(text):
    return np.array([float(v) for v in text.split()])


def origin_of(element):
    """The 4x4 transform of an element's <origin> (identity if it has none)."""
    origin = element.find('origin')
    if origin is None:
        return np.eye(4)
    xyz = numbers(origin.get('xyz', '0 0 0'))
    roll, pitch, yaw = numbers(origin.get('rpy', '0 0 0'))
    return transform(rot_z(yaw) @ rot_y(pitch) @ rot_x(roll), xyz)


class Urdf:
    def __init__(self, text: str):
        self.root = ET.fromstring(text)
        self.links = {link.get('name'): link for link in self.root.findall('link')}
        self.joints = {joint.get('name'): joint for joint in self.root.findall('joint')}
        self.joint_of_child = {j.find('child').get('link'): j for j in self.joints.values()}

    def movable(self):
        return {name for name, j in self.joints.items() if j.get('type') != 'fixed'}

    def limit(self, joint: str):
        element = self.joints[joint].find('limit')
        return {k: float(v) for k, v in element.attrib.items()}

    def axis(self, joint: str):
        return numbers(self.joints[joint].find('axis').get('xyz'))

    def link_pose(self, link: str, positions: dict) -> np.ndarray:
        """The 4x4 pose of ``link`` in the root link's frame for joint ``positions``."""
        chain = np.eye(4)
        while link in self.joint_of_child:
            joint = self.joint_of_child[link]
            kind, q = joint.get('type'), positions[joint.get('name')]
            axis = self.axis(joint.get('name'))
            if kind in ('revolute', 'continuous'):
                motion = transform(axis_angle(axis, q))
            elif kind == 'prismatic':
                motion = transform(translation=q * axis / np.linalg.norm(axis))
            else:
                motion = np.eye(4)
            chain = origin_of(joint) @ motion @ chain
            link = joint.find('parent').get('link')
        return chain

    def visuals(self, link: str, positions: dict):
        """[(4x4 pose of the visual in the root frame, its geometry element)] of ``link``."""
        pose = self.link_pose(link, positions)
        return [(pose @ origin_of(v), v.find('geometry')[0]) for v in self.links[link].findall('visual')]
