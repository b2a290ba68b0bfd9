############################################################################
#
# quadgen external modules, read by PX4 through EXTERNAL_MODULES_LOCATION (see ../README.md).
#
############################################################################

set(config_module_list_external
	modules/quadgen_rl
	PARENT_SCOPE
	)
