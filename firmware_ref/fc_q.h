/* fc_q.h: fixed-point helpers of the compensator step (C99, stdint only, no UB).
 *
 * Mirrors controller/fixed/qformat.py name for name (fc_sat_s32 = sat_s32, fc_rnd =
 * rshift_round, fc_mul_q = mul_q, fc_asl = asl, fc_clamp64 = clamp). Narrowing rounds half
 * away from zero, like the wire quantiser. Right shifts are only applied to non-negative or
 * unsigned values, left shifts are multiplications, and nothing divides, so the results do
 * not depend on implementation-defined behaviour.
 */
#ifndef FC_Q_H
#define FC_Q_H

#include <stdint.h>

/* Saturate an int64 to int32. */
static inline int32_t fc_sat_s32(int64_t x)
{
    return x > INT32_MAX ? INT32_MAX : x < INT32_MIN ? INT32_MIN : (int32_t)x;
}

/* min(max(x, lo), hi), tested in this order (as qformat.clamp). */
static inline int64_t fc_clamp64(int64_t x, int64_t lo, int64_t hi)
{
    return x > hi ? hi : x < lo ? lo : x;
}

/* x / 2^n rounded half away from zero, for every int64 x and 0 <= n <= 63: computed on
 * the unsigned magnitude, so neither -INT64_MIN nor a signed overflow of x + h occurs. */
static inline int64_t fc_rnd(int64_t x, int n)
{
    uint64_t mag, h;
    if (n <= 0) {
        return x;
    }
    h = (uint64_t)1 << (n - 1);
    if (x >= 0) {
        return (int64_t)(((uint64_t)x + h) >> n);
    }
    mag = (uint64_t)0 - (uint64_t)x;
    return -(int64_t)((mag + h) >> n);
}

/* Exact int32 x int32 -> int64 product (|p| <= 2^62), rounded by n bits. */
static inline int64_t fc_mul_q(int32_t a, int32_t b, int n)
{
    return fc_rnd((int64_t)a * (int64_t)b, n);
}

/* x * 2^n (left shift of a negative value is undefined); caller keeps it in range. */
static inline int64_t fc_asl(int64_t x, int n)
{
    return x * ((int64_t)1 << n);
}

#endif /* FC_Q_H */
