# Result of one planning call: ranked rings and collision-free grasps.
# header: frame and stamp of the input the plan was made from.
std_msgs/Header header

# Rings, best ranked first.
Ring[] rings
# Collision-free grasps, best first.
Grasp[] grasps
# Grasp candidates dropped because the gripper would collide with the object.
uint32 rejected_grasps
# Wall-clock time spent planning [s].
float64 planning_time
