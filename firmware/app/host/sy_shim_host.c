/* The host shim of the adapter (see sy_shim_host.h). */
#define _POSIX_C_SOURCE 199309L
#include "sy_shim_host.h"

#include <time.h>

static uint64_t monotonicNs(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000u + (uint64_t)ts.tv_nsec;
}

void sy_shim_host_set_time_us(sy_shim_t *shim, uint64_t t_us)
{
    shim->base_us = t_us;
    shim->mono_base_ns = monotonicNs();
}

int sy_shim_lock(sy_shim_t *shim, int wait)
{
    (void)wait; /* one thread: nobody to wait for */
    if (shim->busy || shim->held) {
        return 0;
    }
    shim->held = 1;
    return 1;
}

void sy_shim_unlock(sy_shim_t *shim)
{
    shim->held = 0;
}

uint64_t sy_shim_time_us(sy_shim_t *shim)
{
    return shim->base_us + (monotonicNs() - shim->mono_base_ns) / 1000u;
}

uint32_t sy_shim_cycles(sy_shim_t *shim)
{
    (void)shim;
    return 0;
}
