/* libFuzzer harness: the controller step with its supervisor, set_gains, tick, link and
   reset, driven by arbitrary bytes. Invariant checked after every call: the volts are
   finite and inside [TPM_VOLTAGE_MIN_V, TPM_VOLTAGE_MAX_V], a step that did not return
   TPM_OK put out the latched fault's reaction (the centre, or the valve class's brake band), and a latched fault stays latched until a reset. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "tpm.h"

/* safe: the step put out the latched fault's reaction: the centre voltage, or for the valve
   class (docs/safety.md) a voltage within [TPM_SUP_BRAKE_V_LO, TPM_SUP_BRAKE_V_HI]. */
static void check_volts(const tpm_real v[3], int safe, int32_t fault)
{
    int i;
    const int brake = (fault == TPM_FAULT_FLOW_INCONSISTENT || fault == TPM_FAULT_SUPPLY_LOW
                       || fault == TPM_FAULT_VOLUME_INCONSISTENT);
    for (i = 0; i < 3; ++i) {
        if (!isfinite(v[i]) || v[i] < TPM_VOLTAGE_MIN_V || v[i] > TPM_VOLTAGE_MAX_V) {
            abort();
        }
        if (safe && v[i] != TPM_VOLTAGE_CENTRE_V && !(brake && v[i] >= TPM_SUP_BRAKE_V_LO && v[i] <= TPM_SUP_BRAKE_V_HI)) {
            abort();
        }
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static tpm_controller ctrl;
    tpm_gains gains;
    tpm_gains defaults;
    tpm_real ref[TPM_N_ACTUATORS][4];
    tpm_real meas[TPM_N_ACTUATORS][3];
    tpm_real volts[3];
    size_t pos = 0;
    int32_t law;
    if (size < 1) {
        return 0;
    }
    law = (int32_t)(data[pos++] % 3U);
    (void)tpm_gains_default(&defaults);
    if (tpm_controller_init(&ctrl, &defaults, law) != TPM_OK) {
        abort();
    }
    while (pos < size) {
        const uint8_t op = data[pos++];
        int32_t fault_before = ctrl.supervisor.fault;
        tpm_status st;
        switch (op % 6U) {
        case 0: /* a step on raw values */
        case 1: /* a step near a valid operating point, with some values replaced */
            if (size - pos < sizeof ref + sizeof meas) {
                return 0;
            }
            memcpy(ref, data + pos, sizeof ref);
            memcpy(meas, data + pos + sizeof ref, sizeof meas);
            pos += sizeof ref + sizeof meas;
            if (op % 6U == 1U) {
                int i;
                for (i = 0; i < TPM_N_ACTUATORS; ++i) {
                    if ((op & 0x10U) == 0U) { ref[i][0] = (tpm_real)0.145; ref[i][1] = (tpm_real)0.0; }
                    if ((op & 0x20U) == 0U) { ref[i][2] = (tpm_real)0.0; ref[i][3] = (tpm_real)0.0; }
                    if ((op & 0x40U) == 0U) { meas[i][0] = (tpm_real)0.145; }
                    if ((op & 0x80U) == 0U) { meas[i][1] = (tpm_real)3.0e5; meas[i][2] = (tpm_real)3.0e5; }
                }
            }
            st = tpm_controller_step(&ctrl, (const tpm_real (*)[4])ref, (const tpm_real (*)[3])meas, volts);
            check_volts(volts, st != TPM_OK, ctrl.supervisor.fault);
            if (fault_before != TPM_FAULT_NONE && (st == TPM_OK || ctrl.supervisor.fault != fault_before)) {
                abort();
            }
            if (st != TPM_OK && ctrl.supervisor.fault == TPM_FAULT_NONE) {
                abort();
            }
            break;
        case 2:
            st = tpm_controller_tick(&ctrl, volts);
            if (st == TPM_E_FAULT) {
                check_volts(volts, 1, TPM_FAULT_NONE);
            }
            break;
        case 3:
            (void)tpm_controller_link_alive(&ctrl);
            break;
        case 4: /* set_gains with raw bytes: rejected sets change nothing */
            if (size - pos < sizeof gains) {
                return 0;
            }
            memcpy(&gains, data + pos, sizeof gains);
            pos += sizeof gains;
            {
                static tpm_controller before;
                memcpy(&before, &ctrl, sizeof ctrl);
                st = tpm_controller_set_gains(&ctrl, &gains);
                if (st != TPM_OK && memcmp(&before, &ctrl, sizeof ctrl) != 0) {
                    abort();
                }
            }
            break;
        default:
            if (tpm_controller_init(&ctrl, &defaults, law) != TPM_OK || ctrl.supervisor.fault != TPM_FAULT_NONE) {
                abort();
            }
            break;
        }
    }
    return 0;
}
