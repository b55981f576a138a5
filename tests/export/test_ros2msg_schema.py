"""The ``ros2msg`` schema text of a recording: rosbag2's concatenation, built without ROS."""

from __future__ import annotations

import pytest

from culvert_vision.ros2.recorder import check_type_name, concatenated_definition, field_types

MSGS = {
    ("pkg", "Outer"): (
        '# a comment line\nuint8 MODE_A=1\nstring NAME = "x"\nHeader header\n'
        "Inner[] inners  # trailing comment\nother_pkg/Leaf[3] leaves\nstring<=8 short\n"
        "float64[9] k\n"
    ),
    ("pkg", "Inner"): "other_pkg/Leaf leaf\nbuiltin_interfaces/Time stamp\n",
    ("other_pkg", "Leaf"): "int32 value\n",
    ("std_msgs", "Header"): "builtin_interfaces/Time stamp\nstring frame_id\n",
    ("builtin_interfaces", "Time"): "int32 sec\nuint32 nanosec\n",
}


def read(pkg: str, name: str) -> str:
    return MSGS[(pkg, name)]


def test_field_types_skip_constants_primitives_and_comments() -> None:
    assert field_types(MSGS[("pkg", "Outer")], "pkg") == [
        "std_msgs/Header",
        "pkg/Inner",
        "other_pkg/Leaf",
    ]


def test_dependencies_follow_depth_first_once_each() -> None:
    text = concatenated_definition("pkg/msg/Outer", read)
    heads = [line for line in text.splitlines() if line.startswith("MSG: ")]
    assert heads == [
        "MSG: std_msgs/Header",
        "MSG: builtin_interfaces/Time",
        "MSG: pkg/Inner",
        "MSG: other_pkg/Leaf",
    ]
    assert text.startswith(MSGS[("pkg", "Outer")].rstrip("\n"))
    assert text.count("=" * 80) == 4


def test_type_names_are_checked() -> None:
    assert check_type_name("sensor_msgs/msg/Image") == ("sensor_msgs", "Image")
    assert check_type_name("sensor_msgs/Image") == ("sensor_msgs", "Image")
    with pytest.raises(ValueError, match="pkg/msg/Type"):
        check_type_name("Image")
