/* libFuzzer harness: the command-link parser alone (tpm_command_decode), the path every received
   frame takes. The first input byte is a flag: odd, the last four bytes of the frame are
   replaced by the CRC-32 of the rest, so that mutations reach the field checks behind the CRC.
   Invariant: an accepted frame decodes to finite values, a known type (MOVE, STOP, FLUSH) and a
   0/1 gripper; a refused one is TPM_E_MESSAGE or, for another version byte, TPM_E_VERSION. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "tpm.h"

static uint32_t crc32_ieee(const uint8_t *p, size_t n)
{
    uint32_t crc = 0xFFFFFFFFu;
    size_t i;
    int bit;
    for (i = 0; i < n; ++i) {
        crc ^= (uint32_t)p[i];
        for (bit = 0; bit < 8; ++bit) {
            crc = (crc & 1u) != 0u ? (crc >> 1) ^ 0xEDB88320u : crc >> 1;
        }
    }
    return crc ^ 0xFFFFFFFFu;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static uint8_t frame[512];
    tpm_command cmd;
    size_t n;
    tpm_status st;
    if (size < 1U) {
        return 0;
    }
    n = size - 1U > sizeof frame ? sizeof frame : size - 1U;
    memcpy(frame, data + 1, n);
    if ((data[0] & 1U) != 0U && n >= 5U) {
        const uint32_t crc = crc32_ieee(frame, n - 4U);
        frame[n - 4U] = (uint8_t)crc;
        frame[n - 3U] = (uint8_t)(crc >> 8);
        frame[n - 2U] = (uint8_t)(crc >> 16);
        frame[n - 1U] = (uint8_t)(crc >> 24);
    }
    st = tpm_command_decode(frame, (uint32_t)n, &cmd);
    if (st == TPM_OK) {
        if (!isfinite(cmd.target_m[0]) || !isfinite(cmd.target_m[1]) || !isfinite(cmd.target_m[2])
            || !isfinite(cmd.duration_s) || cmd.kind < 1U || cmd.kind > 3U
            || (cmd.gripper != 0 && cmd.gripper != 1)) {
            abort();
        }
    } else if (st != TPM_E_MESSAGE && st != TPM_E_VERSION) {
        abort();
    }
    return 0;
}
