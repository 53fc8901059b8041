/* Internal: (cos, sin) at k * 0.5 deg, k = 0 .. SY_TRIG_TABLE_SIZE - 1, in pairs so one
 * address serves both. */
#ifndef SAFEYAW_TRIG_TABLE_H
#define SAFEYAW_TRIG_TABLE_H

#include "safeyaw/config.h"

extern const float sy_trig_table[SY_TRIG_TABLE_SIZE][2];

#endif /* SAFEYAW_TRIG_TABLE_H */
