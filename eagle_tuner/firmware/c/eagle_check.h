/* The numbers a flight controller checks a gain set with, in double precision, static memory:
 * the spectral radius of a small square matrix (balancing, Householder reduction to Hessenberg
 * form, Francis double-shift QR: every eigenvalue, not a bound), a relative Frobenius distance,
 * and an IEEE-754 finiteness test on the bits (no floating-point operation, so no exception even
 * on a signalling NaN). C99. */
#ifndef EAGLE_CHECK_H
#define EAGLE_CHECK_H

#include <stddef.h>
#include <stdint.h>

#define EAGLE_CHECK_NMAX 9

/* Spectral radius max |lambda_i| of the n x n row-major matrix m (1 <= n <= EAGLE_CHECK_NMAX,
 * finite entries). Returns 0 and sets *rho; -1 if n is out of range or an entry is not finite;
 * -2 if the QR iteration did not converge (the caller then cannot show stability: refuse). */
int eagle_spectral_radius(const double *m, int n, double *rho);

/* ||x - ref||_F / ||ref||_F over n entries (||ref||_F = 0 counts as 1). Entries beyond 1e12 in
 * magnitude give 1e300 (no overflow). */
double eagle_rel_frobenius(const double *x, const double *ref, size_t n);

/* 1 if the IEEE-754 binary64 / binary32 with these bits is finite. */
int eagle_finite_bits64(uint64_t bits);
int eagle_finite_bits32(uint32_t bits);
/* The same for a value in memory (bits read with memcpy). */
int eagle_finite_double(double x);
int eagle_finite_float(float x);

#endif
