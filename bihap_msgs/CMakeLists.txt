cmake_minimum_required(VERSION 3.8)
project(bihap_msgs)

# Interfaces of the Bi-Hap node graph (see ../shared/DESIGN.md and the README).
find_package(ament_cmake REQUIRED)
find_package(ament_cmake_python REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)

# Every .msg/.srv file in msg/ and srv/ is an interface of this package.
file(GLOB _msg_files RELATIVE "${CMAKE_CURRENT_SOURCE_DIR}" CONFIGURE_DEPENDS "msg/*.msg")
file(GLOB _srv_files RELATIVE "${CMAKE_CURRENT_SOURCE_DIR}" CONFIGURE_DEPENDS "srv/*.srv")
list(SORT _msg_files)
list(SORT _srv_files)

rosidl_generate_interfaces(${PROJECT_NAME}
  ${_msg_files}
  ${_srv_files}
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)

# bihap_common: the helpers every node uses (parameter table, run-time parameter changes, main,
# diagnostics, angles). A new module here needs a rebuild: this comment names them all.
ament_python_install_package(bihap_common)

if(BUILD_TESTING)
  # Interface definitions have no compiled tests of their own; the message
  # contract is exercised by the Python packages' tests, bihap_common by test/
  # (run with pytest: colcon.meta builds this package with BUILD_TESTING=OFF).
endif()

ament_package()
