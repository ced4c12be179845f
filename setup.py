"""ament_python package rope_caging; also installs with plain pip (no ROS needed).

Building it (pip install [-e] ., colcon build) also compiles the numba kernels into the tree that
is installed (rope_caging/kernels.py), so that the first plan loads them instead of compiling.
"""
import os
import subprocess
import sys
from glob import glob

from setuptools import find_packages, setup
from setuptools.command.build_py import build_py

try:  # setup.py develop (colcon build --symlink-install); setuptools may drop it one day
    from setuptools.command.develop import develop
except ImportError:  # pragma: no cover
    develop = None

package_name = "rope_caging"
HERE = os.path.dirname(os.path.abspath(__file__))


def compile_kernels(tree: str) -> None:
    """Run ``rope-caging compile`` (``python -m rope_caging.kernels``: no more imports than a
    plan) on the package in ``tree``: numba caches the kernels beside
    those sources (``__pycache__/*.nbi, *.nbc``), where the installed package looks for them.
    Never fails the build: without the planner's dependencies here (a build environment without
    pyproject.toml's build requirements) it says so, and the first plan compiles instead.
    ROPE_CAGING_NO_COMPILE=1 skips it."""
    if os.environ.get("ROPE_CAGING_NO_COMPILE"):
        return
    env = dict(os.environ)
    env.pop("NUMBA_CACHE_DIR", None)  # the cache must sit beside the sources it belongs to
    env.pop("NUMBA_DISABLE_JIT", None)
    env["PYTHONPATH"] = os.pathsep.join([tree] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH")
                                                  else []))
    print(f"rope_caging: compiling the numba kernels into {tree} (about three minutes of one core)", flush=True)
    run = subprocess.run([sys.executable, "-m", "rope_caging.kernels"], cwd=tree, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = run.stdout.strip().splitlines() or ["(no output)"]
    if run.returncode == 0:
        print("rope_caging: " + lines[-1], flush=True)
    else:
        print("rope_caging: WARNING: the numba kernels were not compiled at build time, the "
              "first plan compiles them (`rope-caging compile` does it ahead):\n  "
              + "\n  ".join(lines[-5:]), file=sys.stderr, flush=True)


def seed_cache(tree: str) -> int:
    """Copy the numba cache files (``__pycache__/*.nbi, *.nbc``) of the sources here beside the
    same modules in ``tree``, so that compile_kernels there loads what an earlier build or plan
    already compiled (numba checks each entry against the source's content hash, the numba
    version and the CPU, and recompiles what does not fit). Returns the number of files copied."""
    import shutil

    n = 0
    src = os.path.join(HERE, package_name)
    for d, _, files in os.walk(src):
        if os.path.basename(d) != "__pycache__":
            continue
        rel = os.path.relpath(d, src)
        module_dir = os.path.join(tree, package_name, os.path.dirname(rel))
        if not os.path.isdir(module_dir):
            continue
        for f in files:
            if f.endswith((".nbi", ".nbc")):
                os.makedirs(os.path.join(module_dir, "__pycache__"), exist_ok=True)
                shutil.copy2(os.path.join(d, f), os.path.join(module_dir, "__pycache__", f))
                n += 1
    return n


class BuildPy(build_py):
    """build_py, then the kernels compiled into the built tree (pip's wheel, colcon build),
    starting from the sources' own cache where they have one; in an editable build
    (pip install -e) into the sources themselves."""

    def run(self) -> None:
        super().run()
        if os.environ.get("ROPE_CAGING_NO_COMPILE"):
            return
        if getattr(self, "editable_mode", False):
            compile_kernels(HERE)
            return
        tree = os.path.abspath(self.build_lib)
        seed_cache(tree)
        compile_kernels(tree)


COMMANDS = {"build_py": BuildPy}
if develop is not None:
    class Develop(develop):
        """setup.py develop (colcon build --symlink-install), then the kernels compiled in place."""

        def run(self) -> None:
            super().run()
            if not getattr(self, "uninstall", False):
                compile_kernels(HERE)

    COMMANDS["develop"] = Develop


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
    cmdclass=COMMANDS,
    zip_safe=False,  # numba's kernel cache lives beside the sources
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
