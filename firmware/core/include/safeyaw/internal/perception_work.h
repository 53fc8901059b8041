/* Private to perception.c: the layout of the yaw search's workspace
 * sy_perception_work_t (perception.h).
 *
 * In a header of its own so that perception.h shows only what callers set or read
 * (grid_nodes), and complete so that callers can allocate the workspace (statically,
 * inside sy_controller_work_t). The Python bindings see grid_nodes and the size.
 * Included by perception.h only, after sy_pois_t.
 */
#ifndef SAFEYAW_INTERNAL_PERCEPTION_WORK_H
#define SAFEYAW_INTERNAL_PERCEPTION_WORK_H

#include "safeyaw/config.h"

typedef struct {
    int grid_nodes; /* M: samples of H on [-pi, pi) */
    /* SY_CDEF_OPAQUE: cffi sees none of the fields below */
    int table_stride;                         /* grid step in 0.5 deg table entries */
    int search_stride;                        /* search increment in table entries */
    float inv_table_stride;                   /* 1 / table_stride */
    float step_rad;                           /* 2 pi / M [rad] */
    float half_fov_rad;                       /* copied from the sensor [rad] */
    float cos_kappa;                          /* cos(kappa) */
    float quality_scale;                      /* 1 / (1 - cos kappa), from 2 sin^2(kappa/2) */
    int quality;                              /* sy_quality_t */
    float h[2 * SY_MAX_GRID + 5];             /* H at node j (theta = -pi + j step), then
                                                 periodic copies: node M + j is node j */
    float dh[2 * SY_MAX_GRID + 5];            /* dH/dtheta, same layout */
    float weight[SY_MAX_GRID + 2];            /* scratch: Gamma's weights on H ... */
    float weight_d[4];                        /* ... and on dH at a window's edge nodes */
    int weight_first, weight_count;           /* their first node and node count */
    int weight_slope;                         /* 1: they are dGamma/dpsi's (grid windows) */
    float edge_slope[8];                      /* scratch: dGamma/dpsi's edge weights */
    float interior_sums[2][3];                /* scratch: sum H (cos, sin, 1) over nodes ... */
    int interior_first[2], interior_span[2];  /* ... first .. first + span (two kept) */
    int interior_next;                        /* the entry replaced next */
    float gamma_grid[SY_MAX_SEARCH + 1];      /* Gamma-bar on the search grid, then node 0 again */
    int candidate_index[SY_MAX_CANDIDATES];   /* grid maxima to refine, best first */
    float candidate_value[SY_MAX_CANDIDATES]; /* their grid-parabola vertex values */
    sy_pois_t pois;                           /* points built by sy_perception_step */
    const float *explore_h;                   /* e_j during a call, else NULL */
} sy_perception_work_t;

#endif /* SAFEYAW_INTERNAL_PERCEPTION_WORK_H */
