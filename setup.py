"""ament_python package rope_caging; also installs with plain pip (no ROS needed)."""
from glob import glob

from setuptools import find_packages, setup

package_name = "rope_caging"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "bench", "examples"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        ("share/" + package_name + "/launch", glob("launch/*.launch.py")),
        # the interface definitions, for the rosbags typestore of a non-editable install
        ("share/" + package_name + "/msg_defs/msg", glob("msg_defs/msg/*.msg")),
        ("share/" + package_name + "/msg_defs/srv", glob("msg_defs/srv/*.srv")),
    ],
    package_data={package_name: ["data/*.yaml"]},
    include_package_data=True,
    python_requires=">=3.10",
    install_requires=[
        "numpy>=1.24",
        "scipy>=1.10",
        "trimesh>=4.0",
        "python-fcl>=0.7",
        "numba>=0.58",
        "PyYAML>=6.0",
        "rosbags>=0.10",
        "matplotlib>=3.7",
        "manifold3d>=3.0",  # the demo shapes; tested on the 3.x and 4.x lines
        "networkx>=3.0",  # trimesh needs it for winding repair, hole filling and sections
        "fast_simplification>=0.1",  # max_faces: quadric decimation of big meshes, no open3d
    ],
    extras_require={
        "perception": ["open3d>=0.18"],
        # batch runs (rope-caging batch): the engine (Dask.distributed) and Parquet output
        "batch": ["dask[distributed]>=2024.1", "pyarrow>=14"],
        # rope-caging verify: the physics second opinion (a rope shaken around the object)
        "verify": ["pybullet>=3.2"],
        # pytest-xdist: the README's test command runs the files in parallel (-n auto)
        "test": ["pytest>=7", "pytest-xdist>=3.2", "potpourri3d>=1.0", "open3d>=0.18",
                 "hypothesis>=6.100", "dask[distributed]>=2024.1", "pyarrow>=14", "pybullet>=3.2"],
    },
    zip_safe=True,
    maintainer="rope_caging developers",
    maintainer_email="rope-caging@example.com",
    description="Rope caging and grasping planner (Kwok et al., ICRA 2016) for ROS 2 Jazzy",
    license="BSD-3-Clause",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "rope-caging = rope_caging.cli:main",
            "rope_caging_node = rope_caging.ros.node:main",
        ],
    },
)
