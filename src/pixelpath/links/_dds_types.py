"""The IDL structs of the DDS link, with ROS 2's DDS type names (imported only with cyclonedds).

No ``from __future__ import annotations`` here: Cyclone DDS reads the field types from the
annotations at class creation. ``docs/live.md`` has the IDL.
"""

from dataclasses import dataclass

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float64, int32, uint32

__all__ = ["Header_", "RobotState_", "Time_", "TwistStamped_", "Twist_", "Vector3_"]


@dataclass
class Vector3_(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Twist_(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3_
    angular: Vector3_


@dataclass
class Time_(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header_(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time_
    frame_id: str


@dataclass
class TwistStamped_(IdlStruct, typename="geometry_msgs::msg::dds_::TwistStamped_"):
    header: Header_
    twist: Twist_


@dataclass
class RobotState_(IdlStruct, typename="pixelpath_msgs::msg::dds_::RobotState_"):
    header: Header_
    name: str
    u_px: float64
    v_px: float64
    heading_img_rad: float64
    state: str
    speed_mps: float64
    turn_radps: float64
