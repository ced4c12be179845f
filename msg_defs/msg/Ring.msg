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
# Ranking score in [0, 1] (larger first): 1 for a topological cage, 1 - length / escape_length
# for a geometric one, 0 for no cage.
float64 score
# True if the ring cuts the surface in two (a neck); false around a handle.
bool separating
# Cage certificate (DESIGN §6): "topological" (linked with the object), "geometric" (a waist),
# "none" (no cage; only with the parameter cage.keep_all), "" when not classified.
string cage_kind
# Shortest rope loop that can slide off past the ring [m]; +inf for a topological cage.
float64 escape_length
# escape_length - length [m]; +inf for a topological cage.
float64 margin
# True when a rope pushed slightly sideways and re-stretched comes back onto this ring.
bool stable
