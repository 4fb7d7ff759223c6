/* Benchmark driver: replays recorded controller inputs through tpm_controller_step.
   Usage: driver INPUTS.bin REPEATS -> prints "steps seconds" on stdout.
   INPUTS.bin: n records of ref[3][4] then meas[3][3], doubles, native byte order. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "tpm.h"

#define MAX_STEPS 4096

static double refs[MAX_STEPS][3][4];
static double meas[MAX_STEPS][3][3];

int main(int argc, char **argv)
{
    FILE *f;
    size_t n = 0;
    long repeats;
    long r;
    size_t k;
    tpm_gains gains;
    tpm_controller ctrl;
    double volts[3];
    double checksum = 0.0;
    struct timespec t0;
    struct timespec t1;
    if (argc != 3) {
        fprintf(stderr, "usage: %s INPUTS.bin REPEATS\n", argv[0]);
        return 2;
    }
    f = fopen(argv[1], "rb");
    if (f == NULL) {
        perror(argv[1]);
        return 2;
    }
    while (n < MAX_STEPS && fread(refs[n], sizeof refs[n], 1, f) == 1 && fread(meas[n], sizeof meas[n], 1, f) == 1) {
        ++n;
    }
    fclose(f);
    repeats = strtol(argv[2], NULL, 10);
    tpm_gains_default(&gains);
    tpm_controller_init(&ctrl, &gains, TPM_LAW_AIT2FC_STFSMC);
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (r = 0; r < repeats; ++r) {
        for (k = 0; k < n; ++k) {
            if (tpm_controller_step(&ctrl, (const double (*)[4])refs[k], (const double (*)[3])meas[k], volts) != TPM_OK) {
                return 1;
            }
            checksum += volts[0];
        }
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    printf("%zu %.9f %.6f\n", n * (size_t)repeats,
           (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec), checksum);
    return 0;
}
