# One collision-free caging grasp for a two-finger (rope-like) gripper.
# Coordinates are in the frame of the enclosing CagingPlan's header [m].

# Hand pose: position p_g, orientation whose rotation columns are
# x = approach (inward surface normal), y = ring tangent, z = x cross y,
# followed by the tool_frame_rotation parameter.
geometry_msgs/Pose hand_pose
# Finger-tip targets f_0 and f_1.
geometry_msgs/Point[2] finger_tips
# Ring point p_r the grasp was built on.
geometry_msgs/Point ring_point
# Id of the caged ring (Ring.id).
uint32 ring_id
# Grasp score (larger is better; grasps are sorted best first).
float64 score
# Extent of the ring along the hand y axis [m].
float64 width
