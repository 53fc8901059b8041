/* Compiler helpers of the core's hot code, in one place.
 *
 * Why they exist: the M4 build (firmware/m4, and the app inside crazyflie-firmware)
 * compiles with -Os, which optimises for size. It leaves small helpers out of line and
 * loops with a constant trip count rolled, and on the Cortex-M4 a call, or a rolled
 * iteration's counter and branch, costs about as much as a short body. SY_INLINE and
 * SY_UNROLL undo that where `safeyaw bench m4` shows it pays; SY_NOINLINE keeps a big
 * stack frame off the deepest call chain (the 512 B stack budget, `make m4`). Under a
 * compiler without GNU extensions they are plain C. */
#ifndef SAFEYAW_COMPILER_H
#define SAFEYAW_COMPILER_H

#if defined(__GNUC__)
#define SY_INLINE      static inline __attribute__((always_inline))
#define SY_NOINLINE    __attribute__((noinline))
#define SY_UNLIKELY(x) __builtin_expect(!!(x), 0) /* the rare branch out of line */
#define SY_PRAGMA(x)   _Pragma(#x)
/* Write out a loop whose trip count is a constant once inlined: n is that count, or its
 * largest value where the callers pass different constants. */
#define SY_UNROLL(n) SY_PRAGMA(GCC unroll n)
#else
#define SY_INLINE static inline
#define SY_NOINLINE
#define SY_UNLIKELY(x) (x)
#define SY_UNROLL(n)
#endif

#endif /* SAFEYAW_COMPILER_H */
