/* SluggishChute: UnicycleChute's state plus the lagged commands. */
#ifndef PLANT_STATE_H
#define PLANT_STATE_H
#include "chute.h"
typedef struct {
    ChuteState chute;
    double v_lag, omega_lag; /* the commands as the plant applies them */
} ModelState;
#endif
