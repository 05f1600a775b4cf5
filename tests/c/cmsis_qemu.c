/* The CMSIS-DSP target's local controllers on the Cortex-M4F under QEMU
 * (tests/test_embedded_qemu.py::test_cmsis_target_on_the_cortex_m4f).
 *
 * cmsis_unit.h (written by the test) includes the generated <plant>_cmsis.h
 * and names its types and functions ctl_t, ctl_init, ctl_step and N_ACT;
 * cmsis_input.h holds the input sequence (float32, exact hex literals).
 * Every controller is stepped once per sample, as on the target; each line
 * is the sample's outputs as the hex digits of their IEEE-754 bits, then END.
 * Output through semihosting (examples/embedded/cortex-m/startup.c).
 */
#include <stdint.h>
#include <string.h>

#include "semihost.h"
#include "cmsis_unit.h"
#include "cmsis_input.h"

static ctl_t ctl[N_ACT];

int main(void)
{
    char line[16 + 9 * N_ACT];
    static const char hex[] = "0123456789abcdef";
    int a, k, i;
    for (a = 0; a < N_ACT; ++a) {
        ctl_init(&ctl[a], a);
    }
    for (k = 0; k < INPUT_N; ++k) {
        char *p = line;
        for (a = 0; a < N_ACT; ++a) {
            const float32_t v = ctl_step(&ctl[a], input_e[k]);
            uint32_t bits;
            memcpy(&bits, &v, sizeof bits);
            *p++ = ' ';
            for (i = 7; i >= 0; --i) {
                *p++ = hex[(bits >> (4 * i)) & 0xFu];
            }
        }
        *p++ = '\n';
        *p = '\0';
        semihost_write(line);
    }
    semihost_write("END\n");
    return 0;
}
