"""Grasps: the gripper's geometry, collision checks against the object, grasp sampling and scoring along caging rings."""
