/* SluggishChute (test FMU): UnicycleChute with a smaller canopy (5.6 m/s open sink rate), a
 * minimum forward speed and a first-order lag on its speed and turn-rate commands: a plant the
 * onboard software cannot know from the built-in models (onboard.identify). */
#include "parameters.h"
VAR(v_cmd, Real, input, continuous, 0, "m/s", "Commanded forward air speed, clipped to [v_min, v_max], then lagged")
VAR(omega_cmd, Real, input, continuous, 0, "rad/s", "Commanded turn rate, clipped to [-omega_max, omega_max], then lagged")
VAR(omega_max, Real, parameter, fixed, 0.5235987755982988, "rad/s", "Turn-rate bound (30 deg/s)")
VAR(v_min, Real, parameter, fixed, 4, "m/s", "Minimum forward air speed: the canopy cannot stop")
VAR(tau_cmd, Real, parameter, fixed, 1.5, "s", "Time constant of the first-order lag of the speed and turn-rate commands")
