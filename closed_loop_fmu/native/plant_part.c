/* plant_part.c: the PneumaticIsolationTable's model.c (shipped as plant_model.c) as
 * the closed loop's plant part, with its own config.h (plant_config.h); see part.c. */
#define PART_PREFIX cl_plant
#define FMU_CONFIG_HEADER "plant_config.h"
#define PART_MODEL "plant_model.c"
#include "part.c"
