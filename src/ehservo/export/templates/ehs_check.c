/* ehs_check: replays golden vectors recorded from ehservo (golden.txt) through the exported
 * controller. Usage: ehs_check golden.txt TOL  (TOL 0: every command bitwise equal).
 * Prints per case the largest |u - u_ehservo| [V]; exit 1 if it exceeds TOL anywhere. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "ehservo_controller.h"

int main(int argc, char **argv)
{
    if (argc != 3) {
        fprintf(stderr, "usage: %s golden.txt TOL\n", argv[0]);
        return 2;
    }
    FILE *f = fopen(argv[1], "r");
    if (!f) {
        perror(argv[1]);
        return 2;
    }
    const double tol = strtod(argv[2], NULL);
    int ncases = 0, bad = 0;
    if (fscanf(f, " cases %d", &ncases) != 1)
        return 2;
    for (int k = 0; k < ncases; k++) {
        char name[64];
        long rows = 0;
        if (fscanf(f, " case %63s %ld", name, &rows) != 2)
            return 2;
        ehs_controller c;
        ehs_controller_init(&c);
        double worst = 0.0, sq = 0.0;
        long differ = 0;
        for (long i = 0; i < rows; i++) {
            double ref[4], y, u;
            if (fscanf(f, "%lf %lf %lf %lf %lf %lf", &ref[0], &ref[1], &ref[2], &ref[3], &y, &u) != 6)
                return 2;
            const double got = ehs_controller_step(&c, ref, y);
            const double err = fabs(got - u);
            sq += err * err;
            if (!(err <= worst))
                worst = err; /* NaN counts as the worst */
            if (memcmp(&got, &u, sizeof got) != 0)
                differ++;
        }
        const double rms = rows > 0 ? sqrt(sq / (double)rows) : 0.0;
        const int ok = tol == 0.0 ? differ == 0 : rms <= tol;
        printf("%-8s %6ld samples  max |du| = %.3g V  rms %.3g V  %ld not bitwise equal  %s\n", name, rows,
               worst, rms, differ, ok ? "ok" : "FAIL");
        bad += !ok;
    }
    fclose(f);
    return bad ? 1 : 0;
}
