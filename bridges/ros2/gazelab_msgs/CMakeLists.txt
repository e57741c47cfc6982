cmake_minimum_required(VERSION 3.8)
project(gazelab_msgs)
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Detection.msg" "msg/LegendEntry.msg" "msg/WorldEvent.msg" "msg/Landmark.msg"
  "srv/Configure.srv" "srv/StartAction.srv" "srv/FinishAction.srv" "srv/MoveHead.srv"
  "srv/GetFrame.srv" "srv/Advance.srv" "srv/SpawnObject.srv" "srv/GetLandmarks.srv")
ament_package()
