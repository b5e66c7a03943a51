cmake_minimum_required(VERSION 3.0.2)
project(semantic_mapping)

find_package(catkin REQUIRED COMPONENTS
  message_generation
  std_msgs
  sensor_msgs
  geometry_msgs
)

catkin_python_setup()

add_message_files(
  FILES
  Detection.msg
  DetectionArray.msg
  Object.msg
  FrameView.msg
  ObjectArray.msg
  Changes.msg
)

add_service_files(
  FILES
  RemoveObjects.srv
  QueryObjects.srv
  GetAllObjects.srv
  CleanUp.srv
  SaveMap.srv
  LoadMap.srv
)

generate_messages(
  DEPENDENCIES
  std_msgs
  sensor_msgs
  geometry_msgs
)

catkin_package(
  CATKIN_DEPENDS message_runtime std_msgs sensor_msgs geometry_msgs
)

# Executables: every file in nodes/ and tools/ is a Python script with a shebang.
file(GLOB SEMANTIC_MAPPING_SCRIPTS
  RELATIVE ${PROJECT_SOURCE_DIR}
  ${PROJECT_SOURCE_DIR}/nodes/* ${PROJECT_SOURCE_DIR}/tools/*)
if(SEMANTIC_MAPPING_SCRIPTS)
  catkin_install_python(PROGRAMS ${SEMANTIC_MAPPING_SCRIPTS}
    DESTINATION ${CATKIN_PACKAGE_BIN_DESTINATION})
endif()

install(DIRECTORY launch config
  DESTINATION ${CATKIN_PACKAGE_SHARE_DESTINATION})

if(CATKIN_ENABLE_TESTING)
  find_package(rostest REQUIRED)
  file(GLOB SEMANTIC_MAPPING_ROSTESTS ${PROJECT_SOURCE_DIR}/test/rostest/*.test)
  foreach(t ${SEMANTIC_MAPPING_ROSTESTS})
    add_rostest(${t})
  endforeach()
endif()
