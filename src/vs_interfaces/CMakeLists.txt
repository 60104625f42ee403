cmake_minimum_required(VERSION 3.8)
project(vs_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/FeaturePoints.msg"
  "msg/EpisodeResult.msg"
  "msg/ControllerStatus.msg"
  "msg/EpisodeInfo.msg"
  "msg/EpisodeProgress.msg"
  "msg/DetectorStatus.msg"
  "srv/StartEpisode.srv"
  "srv/AbortEpisode.srv"
  DEPENDENCIES std_msgs
)

# ROS 2 wheels from PyPI export include paths of their build machine (/opt/python/...), which
# fail the configure step; drop them (rosidl_generator_py adds this machine's Python and numpy
# include paths itself). On a normal ROS 2 install nothing matches.
get_property(_vs_imported_targets DIRECTORY PROPERTY IMPORTED_TARGETS)
foreach(_vs_target IN LISTS _vs_imported_targets)
  get_target_property(_vs_includes ${_vs_target} INTERFACE_INCLUDE_DIRECTORIES)
  if(_vs_includes)
    list(FILTER _vs_includes EXCLUDE REGEX "^/opt/python/")
    set_target_properties(${_vs_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_vs_includes}")
  endif()
endforeach()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
