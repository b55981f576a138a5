"""The ament_python package that puts culvert-vision's nodes where ``ros2 run`` finds them."""

from setuptools import setup

PACKAGE = "culvert_vision_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=[PACKAGE],
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="culvert-vision maintainers",
    maintainer_email="maintainers@culvert-vision.org",
    description="culvert-vision's ROS 2 nodes (ros2 run culvert_vision_ros ...)",
    license="MIT",
    entry_points={
        "console_scripts": [
            f"{name} = {PACKAGE}.nodes:{name.replace('-', '_')}"
            for name in ("inspect", "bridge", "sim_mission")
        ]
    },
)
