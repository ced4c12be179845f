cmake_minimum_required(VERSION 3.8)
project(rope_caging_interfaces)

if(CMAKE_COMPILER_IS_GNUCXX OR CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  add_compile_options(-Wall -Wextra -Wpedantic)
endif()

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(sensor_msgs REQUIRED)
find_package(shape_msgs REQUIRED)

# The same files are registered off ROS by rope_caging.ros.interfaces (rosbags typestore).
rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Ring.msg"
  "msg/Grasp.msg"
  "msg/CagingPlan.msg"
  "msg/StampedMesh.msg"
  "srv/PlanGrasps.srv"
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs sensor_msgs shape_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
