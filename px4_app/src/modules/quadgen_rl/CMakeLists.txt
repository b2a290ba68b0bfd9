############################################################################
#
# quadgen_rl: the generated quadgen controller, baked actor and gain law (C99, float) and the
# flight-mode unit quadgen_modes (the reference in each mode, the take-off state machine) in a thin
# PX4 work-queue wrapper.  The C files are not copied into this tree: they are compiled straight
# from the quadgen checkout's generated/c (written by `make codegen` and `quadgen export`), so the
# code that flies is the code the host tests, SITL, the fuzzer and the QEMU check ran.  Point
# QUADGEN_GENERATED_DIR elsewhere (cmake -DQUADGEN_GENERATED_DIR=...) to fly another copy.  The
# module's PX4 parameters (QGroundControl's names, defaults and ranges) are generated too, from the one
# description the generated table of quadgen_px4_params.h comes from: generated/px4/module.yaml beside
# generated/c (make codegen), or for a set exported elsewhere (its folder has no ../px4), the quadgen
# checkout's own (its content does not depend on the exported parameters or actor).
#
############################################################################

if(NOT QUADGEN_GENERATED_DIR)
	get_filename_component(QUADGEN_GENERATED_DIR ${CMAKE_CURRENT_LIST_DIR}/../../../../generated/c ABSOLUTE)
endif()

set(QUADGEN_C_SOURCES
	${QUADGEN_GENERATED_DIR}/quadgen_controller.c
	${QUADGEN_GENERATED_DIR}/quadgen_actor.c
	${QUADGEN_GENERATED_DIR}/quadgen_autopilot.c
	${QUADGEN_GENERATED_DIR}/quadgen_modes.c
	)

# PX4's px4_add_module prepends ${CMAKE_CURRENT_SOURCE_DIR}/ to each MODULE_CONFIG entry: a relative path.
set(QUADGEN_MODULE_YAML ${QUADGEN_GENERATED_DIR}/../px4/module.yaml)
if(NOT EXISTS ${QUADGEN_MODULE_YAML})
	set(QUADGEN_MODULE_YAML ${CMAKE_CURRENT_LIST_DIR}/../../../../generated/px4/module.yaml)
endif()
get_filename_component(QUADGEN_MODULE_YAML ${QUADGEN_MODULE_YAML} ABSOLUTE)
file(RELATIVE_PATH QUADGEN_MODULE_CONFIG ${CMAKE_CURRENT_SOURCE_DIR} ${QUADGEN_MODULE_YAML})

foreach(src ${QUADGEN_C_SOURCES} ${QUADGEN_GENERATED_DIR}/quadgen_px4_params.h ${QUADGEN_MODULE_YAML})
	if(NOT EXISTS ${src})
		message(FATAL_ERROR "quadgen_rl: ${src} not found; in the quadgen checkout run `make codegen` "
			"(controller, autopilot, modes, parameters) and `quadgen export [CHECKPOINT]` (actor), or set "
			"QUADGEN_GENERATED_DIR")
	endif()
endforeach()

# The generated C is built exactly as it was verified (tests, SITL, QEMU): IEEE single precision with
# no contraction or re-association (PX4 builds with unsafe-math optimisations), and the generated
# guards compare floats with == on purpose (PX4 warns with -Wfloat-equal).
set(QUADGEN_C_FLAGS "-fno-unsafe-math-optimizations -fno-fast-math -ffp-contract=off -Wno-float-equal")
set_source_files_properties(${QUADGEN_C_SOURCES} PROPERTIES COMPILE_FLAGS "${QUADGEN_C_FLAGS}")

px4_add_module(
	MODULE modules__quadgen_rl
	MAIN quadgen_rl
	STACK_MAIN 2048
	INCLUDES
		${QUADGEN_GENERATED_DIR}
	SRCS
		QuadgenRl.cpp
		QuadgenRl.hpp
		${QUADGEN_C_SOURCES}
	MODULE_CONFIG
		${QUADGEN_MODULE_CONFIG}
	EXTERNAL
	)
