/* controller_part.c: the MultirateMPCController's model.c (shipped as
 * controller_model.c) as the closed loop's controller part, with its own config.h
 * (controller_config.h); see part.c. */
#define PART_PREFIX cl_controller
#define FMU_CONFIG_HEADER "controller_config.h"
#define PART_MODEL "controller_model.c"
#include "part.c"
