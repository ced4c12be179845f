# Result of one planning call: ranked rings and collision-free grasps.
# header: frame and stamp of the input the plan was made from.
std_msgs/Header header

# Rings, best ranked first.
Ring[] rings
# Collision-free grasps, best first.
Grasp[] grasps
# All rejected grasp candidates, for every reason (collision, unreachable, ...).
uint32 rejected_grasps
# The same candidates by reason: rejection_counts[i] were rejected for rejection_reasons[i]
# (e.g. finger_collision, palm_collision, inside, tips_cross); the counts sum to rejected_grasps.
string[] rejection_reasons
uint32[] rejection_counts
# False when a deadline (planning_timeout, or the request's timeout) stopped planning early:
# the rings and grasps given are certified, but others may be missing.
bool complete
# Wall-clock time spent planning [s].
float64 planning_time
