/* Internal float approximations with stated, tested error bounds
 * (tests/c/test_fastmath.c checks them against double libm):
 *   sy_log1p_fast   |rel err| <= 3e-7 for x > -1 (normal results)
 *   sy_atan2_fast   |abs err| <= 4e-7 rad
 *   sy_sincos       |abs err| <= 5e-7 for |angle| <= SY_MAX_ABS_ANGLE_RAD
 *   sy_exp_fast     |rel err| <= 1.5e-7 for x in [-87, 88], 0 below
 * They avoid newlib's logf/atan2f/sinf/expf (100-250 cycles each on the M4) in the
 * per-node loops; each costs one VDIV at most. */
#ifndef SAFEYAW_FASTMATH_H
#define SAFEYAW_FASTMATH_H

#include <math.h>
#include <stdint.h>
#include <string.h>

#include "compiler.h"
#include "safeyaw/config.h"
#include "trig_table.h"

#define SY_LN2     0.693147180559945309f
#define SY_SQRT2   1.41421356237309505f
#define SY_HALF_PI 1.57079632679489662f

/* 2 atanh(s) for |s| <= 0.1716: 2 s (1 + z P(z)), z = s^2, P a relative-error
 * minimax fit of degree 2 (truncation 8e-10 relative; float rounding dominates). */
SY_INLINE float sy_two_atanh_small(float s)
{
    const float z = s * s;
    float p = 0.14935343f;
    p = p * z + 0.19988791f;
    p = p * z + 0.33333388f;
    return 2.0f * s * (p * z + 1.0f);
}

/* ln(1 + x) = offset + 2 atanh(num / den) with |num / den| <= 0.1716 and den in
 * [1.70, 2.42]: the argument reduction of sy_log1p_fast, on its own so that a caller
 * can fold the division into another one (the H kernel does). 1 + x = mant * 2^e with
 * mant in (0.7, 1.42], and inv_pow2 = 2^-e, so 1 / (1 + x) = inv_pow2 / mant costs the
 * caller no second division either. Requires x > -1 and 1 + x normal. */
typedef struct {
    float num, den, offset, mant, inv_pow2;
} sy_log1p_reduced_t;

SY_INLINE sy_log1p_reduced_t sy_log1p_reduce(float x)
{
    /* 1 + x = m 2^e with m in (sqrt(1/2), sqrt(2)]; no float compare on x itself. */
    const float u = 1.0f + x;
    uint32_t bits;
    memcpy(&bits, &u, sizeof bits);
    int exponent = (int)((bits >> 23) & 0xffu) - 127;
    bits = (bits & 0x007fffffu) | 0x3f800000u; /* mantissa in [1, 2) */
    float m;
    memcpy(&m, &bits, sizeof m);
    if (m > SY_SQRT2) {
        m *= 0.5f;
        exponent += 1;
    }
    sy_log1p_reduced_t r;
    r.num = m - 1.0f;
    r.den = m + 1.0f;
    if (exponent == 0) { /* x in (-0.29, 0.41]: use x itself, 1 + x lost its low bits */
        r.num = x;
        r.den = 2.0f + x;
    }
    r.mant = m;
    r.offset = (float)exponent * SY_LN2;
    bits = (uint32_t)(127 - exponent) << 23; /* 2^-e: e in [-126, 127] for normal 1 + x */
    memcpy(&r.inv_pow2, &bits, sizeof r.inv_pow2);
    return r;
}

/* ln(1 + x), accurate in relative terms also for tiny x. Requires x > -1. */
SY_INLINE float sy_log1p_fast(float x)
{
    const sy_log1p_reduced_t r = sy_log1p_reduce(x);
    return r.offset + sy_two_atanh_small(r.num / r.den);
}

/* atan(t) for |t| <= 1: t p(t^2), weighted least-squares minimax fit of degree 7. */
SY_INLINE float sy_atan_unit(float t)
{
    const float t2 = t * t;
    float p = -0.00405456f;
    p = p * t2 + 0.02186293f;
    p = p * t2 - 0.05591229f;
    p = p * t2 + 0.09642195f;
    p = p * t2 - 0.13908629f;
    p = p * t2 + 0.19946566f;
    p = p * t2 - 0.3332986f;
    p = p * t2 + 0.99999934f;
    return t * p;
}

/* atan2(y, x) in (-pi, pi]; atan2(0, 0) is 0. */
SY_INLINE float sy_atan2_fast(float y, float x)
{
    const float ax = fabsf(x);
    const float ay = fabsf(y);
    float angle;
    if (ay <= ax) {
        if (ax == 0.0f) {
            return 0.0f;
        }
        angle = sy_atan_unit(ay / ax);
    } else {
        angle = SY_HALF_PI - sy_atan_unit(ax / ay);
    }
    if (x < 0.0f) {
        angle = SY_PI - angle;
    }
    return (y < 0.0f) ? -angle : angle;
}

/* floor(x) for |x| < 2^31 without a libm call (floorf is one on the M4). */
SY_INLINE float sy_floor(float x)
{
    const float t = (float)(int32_t)x; /* truncates toward zero */
    return (t > x) ? t - 1.0f : t;
}

/* Wrap an angle with |angle| <= SY_MAX_ABS_ANGLE_RAD into [-pi, pi). 2 pi is split
 * into an exactly representable head and a tail (Cody-Waite), so k * 2 pi is
 * subtracted without the 1.7e-7 rad per turn that float(2 pi) would cost. */
SY_INLINE float sy_wrap_pi(float angle)
{
    const float turns = sy_floor((angle + SY_PI) * (1.0f / SY_TWO_PI));
    return (angle - turns * 6.28125f) - turns * 1.93530717958647692e-3f;
}

/* e^x = 2^k e^r, k = round(x / ln 2), r reduced with a two-part (Cody-Waite) ln 2 so
 * |r| <= 0.347, e^r from a relative-error minimax polynomial of degree 6 (truncation
 * 3e-9), 2^k added to the exponent bits. Bit-identical wherever float is IEEE, unlike
 * libm's expf. |rel err| <= 1.5e-7 for x in [-87, 88]; 0 below -87 (e^x < 1.7e-38). */
SY_INLINE float sy_exp_fast(float x)
{
    if (!(x >= -87.0f)) {
        return 0.0f;
    }
    const float k = sy_floor(x * 1.44269504f + 0.5f);
    const float r = (x - k * 0.693145751953125f) - k * 1.42860677e-6f;
    float q = 0.0013814577f;
    q = q * r + 0.008368703f;
    q = q * r + 0.04166839f;
    q = q * r + 0.16666521f;
    q = q * r + 0.49999994f;
    const float p = 1.0f + (r + r * (r * q)); /* in [0.70, 1.42] */
    uint32_t bits;
    memcpy(&bits, &p, sizeof bits);
    bits += (uint32_t)(int32_t)k << 23; /* k in [-125, 127]: stays a normal number */
    float result;
    memcpy(&result, &bits, sizeof result);
    return result;
}

/* cos and sin from the 0.5 deg table plus a third-order correction (|d| <= 0.25 deg). */
static inline void sy_sincos(float angle, float *c, float *s)
{
    const float steps = sy_wrap_pi(angle) * ((float)SY_TRIG_TABLE_SIZE / SY_TWO_PI);
    const float k = sy_floor(steps + 0.5f);
    const float d = (steps - k) * (SY_TWO_PI / (float)SY_TRIG_TABLE_SIZE);
    int index = (int)k;
    if (index < 0) {
        index += SY_TRIG_TABLE_SIZE;
    }
    if (index >= SY_TRIG_TABLE_SIZE) {
        index -= SY_TRIG_TABLE_SIZE;
    }
    const float cd = 1.0f - 0.5f * d * d;
    const float sd = d - d * d * d * (1.0f / 6.0f);
    *c = sy_trig_table[index][0] * cd - sy_trig_table[index][1] * sd;
    *s = sy_trig_table[index][1] * cd + sy_trig_table[index][0] * sd;
}

#endif /* SAFEYAW_FASTMATH_H */
