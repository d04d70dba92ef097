/* SluggishChute: the parameter table of plant/chute/parameters.h with its own defaults (another
 * tool's parachute: a smaller canopy, area_open = 34.05 m2, sinks at 5.6 m/s open). Found before
 * plant/chute/parameters.h because the including folder is searched first. */

/* outputs */
VAR(x, Real, output, continuous, 0, "m", "East position in the local frame")
VAR(y, Real, output, continuous, 0, "m", "North position in the local frame")
VAR(z, Real, output, continuous, 0, "m", "Height above ground")
VAR(vx, Real, output, continuous, 0, "m/s", "East ground velocity")
VAR(vy, Real, output, continuous, 0, "m/s", "North ground velocity")
VAR(vz, Real, output, continuous, 0, "m/s", "Vertical ground velocity (negative while falling)")
VAR(heading, Real, output, continuous, 0, "rad", "Direction of forward motion from +x counter-clockwise (0 for the linear model)")
VAR(phase, Integer, output, discrete, 0, "", "0 free fall, 1 canopy opening, 2 open and steerable, 3 landed")
VAR(wind_total_x, Real, output, continuous, 0, "m/s", "Wind acting on the parachute this step, east: mean + turbulence + input")
VAR(wind_total_y, Real, output, continuous, 0, "m/s", "Wind acting on the parachute this step, north")
VAR(wind_total_z, Real, output, continuous, 0, "m/s", "Wind acting on the parachute this step, up")
VAR(touchdown_time, Real, output, discrete, -1, "s", "Time of ground contact, interpolated inside the step (-1 before)")

/* inputs common to both kinds */
VAR(brake_cmd, Real, input, continuous, 0, "m/s", "Reduction of the sink rate, clipped to [0, (1 - brake_min_fraction) * open sink rate]")
VAR(wind_x, Real, input, continuous, 0, "m/s", "External wind, east, added to the FMU's own wind model")
VAR(wind_y, Real, input, continuous, 0, "m/s", "External wind, north")
VAR(wind_z, Real, input, continuous, 0, "m/s", "External wind, up")

/* initial state */
VAR(x0, Real, parameter, fixed, 0, "m", "Initial east position")
VAR(y0, Real, parameter, fixed, 0, "m", "Initial north position")
VAR(z0, Real, parameter, fixed, 1000, "m", "Initial height above ground")
VAR(heading0, Real, parameter, fixed, 0, "rad", "Initial heading (unicycle; ignored by the linear model)")
VAR(seed, Integer, parameter, fixed, 1, "", "Seed of the FMU's own noise generator (xoshiro256**)")

/* body and air */
VAR(mass, Real, parameter, fixed, 100, "kg", "Total mass")
VAR(rho, Real, parameter, fixed, 1.225, "kg/m3", "Air density")
VAR(g, Real, parameter, fixed, 9.81, "m/s2", "Gravitational acceleration")
VAR(cda_closed, Real, parameter, fixed, 0.5294653, "m2", "Drag area of the closed canopy (55 m/s terminal speed at the defaults)")
VAR(cd_open, Real, parameter, fixed, 1.5, "", "Drag coefficient of the open canopy")
VAR(area_open, Real, parameter, fixed, 34.048313202832155, "m2", "Area of the open canopy (5.6 m/s sink rate at the defaults)")

/* deployment, opening, braking */
VAR(deploy_settle_accel, Real, parameter, fixed, 0.1, "m/s2", "Default deployment rule: open when the free-fall deceleration |dvz/dt| falls below this")
VAR(deploy_altitude, Real, parameter, fixed, 0, "m", "Open at or below this height instead (0: off)")
VAR(deploy_time, Real, parameter, fixed, -1, "s", "Open this long after the start instead (-1: off)")
VAR(inflation_s, Real, parameter, fixed, 3, "s", "Canopy inflation time: the drag area rises linearly to the open value")
VAR(brake_min_fraction, Real, parameter, fixed, 0.25, "", "Minimum sink rate as a fraction of the open-canopy sink rate")

/* actuators */
VAR(v_max, Real, parameter, fixed, 13, "m/s", "Horizontal speed bound")
VAR(noise_fraction, Real, parameter, fixed, 0.0333333333333333, "", "Actuator noise sigma as a fraction of each command bound (0.1 at coverage 3)")

/* wind model */
VAR(wind_mean_x, Real, parameter, fixed, 0, "m/s", "Mean wind, east")
VAR(wind_mean_y, Real, parameter, fixed, 0, "m/s", "Mean wind, north")
VAR(wind_mean_z, Real, parameter, fixed, 0, "m/s", "Mean wind, up")
VAR(wind_sigma, Real, parameter, fixed, 0, "m/s", "Turbulence sigma per axis")
VAR(wind_tau, Real, parameter, fixed, 0, "s", "Turbulence correlation time (0: white, held over one communication step)")

/* numerics */
VAR(step_s, Real, parameter, fixed, 0.01, "s", "Internal integration step (RK4)")
