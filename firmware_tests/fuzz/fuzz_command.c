/* libFuzzer harness: the command link (decode, submit, the on-target trajectory) on
   arbitrary bytes. Invariant: the references stay finite and the queue's counters agree. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>

#include "tpm.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static tpm_motion motion;
    tpm_command cmd;
    const tpm_real home[3] = {(tpm_real)0.0, (tpm_real)0.0, (tpm_real)-0.666};
    tpm_real cart[4][3];
    tpm_real ref[TPM_N_ACTUATORS][4];
    int32_t gripper;
    size_t pos = 0;
    int i;
    if (tpm_motion_init(&motion, home, 0u) != TPM_OK) {
        abort();
    }
    (void)tpm_command_decode(data, (uint32_t)(size > 4096U ? 4096U : size), &cmd);
    while (pos < size) {
        const size_t n = (size_t)data[pos] % 64U;
        pos += 1U;
        if (n > size - pos) {
            break;
        }
        (void)tpm_motion_submit(&motion, data + pos, (uint32_t)n);
        pos += n;
        for (i = 0; i < 3; ++i) {
            int j;
            if (tpm_motion_step(&motion, cart, ref, &gripper) != TPM_OK) {
                abort();
            }
            for (j = 0; j < 4; ++j) {
                if (!isfinite(ref[0][j]) || !isfinite(ref[1][j]) || !isfinite(ref[2][j])) {
                    abort();
                }
            }
        }
        if (motion.count > 16U || motion.accepted + motion.rejected == 0U) {
            abort();
        }
    }
    return 0;
}
