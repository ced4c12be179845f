"""Fixtures of the real-ROS tests (rclpy is imported only when a fixture is used)."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

import ros_harness  # noqa: E402


@pytest.fixture(scope="session")
def client():
    """One rclpy client node (private context, spun in a thread) for the whole session."""
    c = ros_harness.Client("rope_caging_real_test")
    yield c
    c.close()
