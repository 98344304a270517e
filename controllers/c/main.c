/* Closes the loop of psmc2.h on a unit mass (1 kg, no friction) under PSMC2+AFF: the
 * virtual object (m = b = 1) pushes with f_d = 2 N against a wall at p = 0.01 m (1e4 N/m),
 * for 3 s at 1 kHz; prints t, p, p_d, tau every 0.3 s.
 *   cc -std=c99 -O2 -ffp-contract=off -Wall -Wextra -Werror -pedantic main.c -o demo -lm */
#include <stdio.h>
#include "psmc2.h"

int main(void)
{
    psmc2_gains g = {60000.0, 1000.0, 90000.0, 1.0, 0.4, 0.04, 20.0}; /* K B L M H J F */
    psmc2_vo_params vo = {1.0, 1.0, -INFINITY, INFINITY, INFINITY};   /* m b lower upper v_max */
    psmc2_joint js[1];
    psmc2_vo_joint vs[1];
    psmc2_servo servo;
    psmc2_admittance adm;
    double T = 1e-3, p = 0.0, v = 0.0, p_d = 0.0, tau = 0.0, f, f_d = 2.0, zero = 0.0;
    int k;
    if (psmc2_init(&servo, js, 1, PSMC2_PSMC2_AFF, PSMC2_RETUNE_PAPER, T, &g, NULL) != PSMC2_OK
        || psmc2_adm_init(&adm, vs, 1, T, &vo, NULL) != PSMC2_OK)
        return 1;
    psmc2_reset(&servo, &zero, &zero);
    psmc2_adm_reset(&adm, &zero);
    for (k = 0; k <= 3000; ++k) {
        f = p > 0.01 ? 1e4 * (p - 0.01) : 0.0; /* force from the robot on the wall */
        psmc2_adm_step(&adm, &f, &f_d, &p_d);
        psmc2_step(&servo, &p_d, &p, &tau);
        if (k % 300 == 0) printf("t=%.1f p=%.7f p_d=%.7f tau=%+.4f\n", k * T, p, p_d, tau);
        v += T * (tau - f); /* unit mass, semi-implicit Euler */
        p += T * v;
    }
    return 0;
}
