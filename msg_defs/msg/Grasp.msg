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
# Pre-grasp hand pose: approach_distance back along -x from hand_pose, hand open.
geometry_msgs/Pose pre_grasp_pose
# Unit approach direction (hand x) and the distance from pre_grasp_pose to hand_pose [m].
geometry_msgs/Vector3 approach_direction
float64 approach_distance
# Unit retreat direction after the hand has closed (up).
geometry_msgs/Vector3 retreat_direction
# Distance between the finger tips of the open hand, and in the cage configuration [m].
float64 open_width
float64 closing_width
# Hand model that planned the grasp: soft (cable-driven fingers) | rigid.
string hand_model
# Cable stroke of finger 0 and finger 1 [m] (soft hand; NaN for the rigid hand): open (0),
# cage (the closed hand around the ring, not touching) and grasp (wrapped onto the ring);
# in metres whatever the input's units (they drive the linear motors).
float64[2] stroke_open
float64[2] stroke_cage
float64[2] stroke_grasp
# Margins [m]; NaN = not applicable or unknown (see rope_caging.grasps).
# cage_kind: topological | geometric | none | unknown (no cage record).
string cage_kind
float64 cage_margin
float64 loop_margin
float64 loop_length
float64 clearance
float64 approach_clearance
float64 enclosure_margin
float64 tip_depth_margin
float64 opening_margin
float64 reach_margin
float64 table_margin
