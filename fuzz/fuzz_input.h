/* Shared by the libFuzzer targets: read the fuzz bytes as a stream of small integers and
 * floats. A float is a mode byte plus payload: raw bit patterns, one of a table of special
 * values (NaN, inf, FLT_MAX, huge, tiny, signed zeros), or a 16-bit fraction of a scale.
 * Reading past the end gives zeros, so every input decodes. */
#ifndef SAFEYAW_FUZZ_INPUT_H
#define SAFEYAW_FUZZ_INPUT_H

#include <float.h>
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* An invariant of a target: abort (a finding) when it fails. */
#define FUZZ_CHECK(cond)                                                                           \
    do {                                                                                           \
        if (!(cond)) {                                                                             \
            abort();                                                                               \
        }                                                                                          \
    } while (0)

typedef struct {
    const uint8_t *p;
    size_t n;
} fz_t;

static inline uint8_t fz_u8(fz_t *f)
{
    if (f->n == 0) {
        return 0;
    }
    f->n--;
    return *f->p++;
}

static inline uint32_t fz_u32(fz_t *f)
{
    uint32_t v = 0;
    for (int i = 0; i < 4; i++) {
        v = (v << 8) | fz_u8(f);
    }
    return v;
}

static inline float fz_float(fz_t *f, float scale)
{
    static const float special[16] = {0.0f,     -0.0f,   NAN,   INFINITY, -INFINITY, FLT_MAX,
                                      -FLT_MAX, FLT_MIN, 1e30f, -1e30f,   1e-30f,    1e6f,
                                      -1e6f,    1e7f,    1.0f,  -1.0f};
    const uint8_t mode = fz_u8(f);
    if ((mode & 7) == 0) {
        const uint32_t u = fz_u32(f);
        float x;
        memcpy(&x, &u, sizeof x);
        return x;
    }
    if ((mode & 7) == 1) {
        return special[fz_u8(f) & 15];
    }
    const uint8_t hi = fz_u8(f);
    const int16_t q = (int16_t)(uint16_t)(((unsigned)hi << 8) | fz_u8(f));
    return scale * ((float)q / 32768.0f);
}

#endif /* SAFEYAW_FUZZ_INPUT_H */
