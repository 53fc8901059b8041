/* Fixed capacities and float tolerances shared by every safeyaw core module.
 * Capacities size the caller-owned workspaces; nothing in the core allocates. */
#ifndef SAFEYAW_CONFIG_H
#define SAFEYAW_CONFIG_H

#include <float.h>

#define SY_VERSION_MAJOR 0
#define SY_VERSION_MINOR 1
#define SY_VERSION_PATCH 0

#define SY_MAX_POIS        32  /* points of interest (obstacles) per perception call */
#define SY_MAX_OBSTACLES   32  /* CBF rows / obstacle tracks */
#define SY_MAX_GRID        360 /* samples of H(theta) on [-pi, pi): finest step 1 deg */
#define SY_MIN_GRID        16  /* coarsest H sampling accepted */
#define SY_MAX_SEARCH      360 /* yaw search grid points: finest increment 1 deg */
#define SY_MIN_SEARCH      4   /* coarsest search grid: 90 deg */
#define SY_MAX_CANDIDATES  8   /* grid local maxima refined by the yaw search */
#define SY_TRIG_TABLE_SIZE 720 /* cos/sin table at 0.5 deg */
/* Bearings of the exploration term (ours), 18 deg apart: on the H nodes of every H step
 * that divides 18 deg. */
#define SY_EXPLORE_BEARINGS 20
#define SY_EXPLORE_MAX      1e30f /* bound of an exploration value e_j */
/* Input bounds: beyond them float32 intermediates could overflow (status SY_ERR_RANGE). */
#define SY_RISK_EXP_MAX      20.0f /* clamp of -gamma*h in eq. Peak (status SY_CLAMPED) */
#define SY_ALPHA_MAX         1e20f /* peak height alpha_k and alpha_obs * e^SY_RISK_EXP_MAX */
#define SY_ALPHA_OBS_MAX     1e10f /* nominal peak height alpha_obs */
#define SY_BETA_MIN          1e-9f /* dissipation beta_k [1/m^2]; eq. Dissipation clamps to it */
#define SY_BETA_MAX          1e9f  /* [1/m^2] */
#define SY_DISTANCE_MAX_M    1e3f  /* ranges r_k and rho [m] */
#define SY_MAX_ABS_ANGLE_RAD 50.0f /* angle inputs (about 16 pi) [rad] */
#define SY_MIN_HALF_FOV_RAD  8.7266463e-3f /* 0.5 deg: narrower windows lose Gamma to rounding */
#define SY_RATE_MAX          1e6f          /* gamma, lambda, epsilon */

#define SY_PI     3.14159265358979323846f
#define SY_TWO_PI 6.28318530717958647692f

/* Tolerances derive from the float epsilon, never from double-precision habits. */
#define SY_EPS FLT_EPSILON

#endif /* SAFEYAW_CONFIG_H */
