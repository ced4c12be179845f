# A triangle mesh with the frame and stamp it was perceived in.
std_msgs/Header header
shape_msgs/Mesh mesh
