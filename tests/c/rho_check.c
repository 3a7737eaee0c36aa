/* Reads "n a11 a12 ... ann" lines from stdin and prints "status rho" for each (eagle_check.h):
 * tests/test_firmware_c.py holds the spectral radius to numpy's and the stability verdict to
 * core.gainset.validate's. */
#include <stdio.h>

#include "eagle_check.h"

int main(void) {
    int n, i;
    double m[EAGLE_CHECK_NMAX * EAGLE_CHECK_NMAX], rho;
    while (scanf("%d", &n) == 1) {
        if (n < 1 || n > EAGLE_CHECK_NMAX) return 1;
        for (i = 0; i < n * n; i++)
            if (scanf("%lf", &m[i]) != 1) return 1;
        rho = -1.0;
        i = eagle_spectral_radius(m, n, &rho);
        printf("%d %.17g\n", i, rho);
    }
    return 0;
}
