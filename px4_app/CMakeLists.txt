############################################################################
#
# quadgen PX4 external module tree (PX4 v1.14): EXTERNAL_MODULES_LOCATION points here.
#
# PX4 itself reads ${EXTERNAL_MODULES_LOCATION}/src/CMakeLists.txt (PX4-Autopilot/CMakeLists.txt:
# add_subdirectory("${EXTERNAL_MODULES_LOCATION}/src" external_modules), then one add_subdirectory per
# entry of config_module_list_external).  This top-level file lets a PX4 fork or another CMake
# project that adds this folder with add_subdirectory() see the same module list.
#
############################################################################

add_subdirectory(src)
set(config_module_list_external ${config_module_list_external} PARENT_SCOPE)
