/* The adapter's shim on the host (the udp fake, tests): one thread, so the lock is a
 * flag that a test can hold to play the other task; the clock is the caller's time
 * base advanced by the host's monotonic clock, so compute times are real host
 * microseconds; there is no cycle counter (0). */
#ifndef SAFEYAW_SY_SHIM_HOST_H
#define SAFEYAW_SY_SHIM_HOST_H

#include <stdint.h>

#include "sy_adapter.h"

/* SY_CDEF_BEGIN */
struct sy_shim {
    uint64_t base_us;      /* the caller's clock at the last sy_shim_host_set_time_us [us] */
    uint64_t mono_base_ns; /* the monotonic clock then [ns] */
    int busy;              /* nonzero: the lock is held elsewhere (every lock call fails) */
    int held;              /* 1 while the adapter holds it */
};

/* Start the clock at t_us of the caller's time base. */
void sy_shim_host_set_time_us(sy_shim_t *shim, uint64_t t_us);
/* SY_CDEF_END */

#endif /* SAFEYAW_SY_SHIM_HOST_H */
