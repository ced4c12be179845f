"""ROS 2 layer of rope_caging.

Everything here except :mod:`rope_caging.ros.node` is plain Python (no rclpy): message
conversions (:mod:`.conversions`) and the rosbags typestore with our interfaces (:mod:`.interfaces`).
The node's request handling, work queue and parameter checks are :mod:`rope_caging.service.planning`.
"""
