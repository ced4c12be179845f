# One caging ring: a locally shortest closed rope on the object's surface.
# Coordinates are in the frame of the enclosing CagingPlan's header [m].

# Ring id; Grasp.ring_id refers to it.
uint32 id
# Ring polyline on the surface; the first point is not repeated at the end.
geometry_msgs/Point[] points
# Inward unit surface normal at each point (same length as points).
geometry_msgs/Vector3[] normals
# Length of the stretched ring [m].
float64 length
# Length of the isocurve the ring was stretched from [m].
float64 initial_length
# Number of initial rings that converged onto this ring.
uint32 support
# Ranking score: how far the ring moved while stretching (larger first).
float64 score
# True if the ring cuts the surface in two (a neck); false around a handle.
bool separating
