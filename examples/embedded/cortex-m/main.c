/* Bare-metal replay of a recorded closed-loop sequence through the generated
 * controllers on a Cortex-M4F (thumb, hard-float single precision).
 *
 * record.h (written by check.py from a closed-loop simulation of the design)
 * holds, per fast step, the position errors e = r - y the local controllers
 * saw, and per slow period the frozen measurements y and the previous
 * period's delay d_prev.  units.h (also from check.py) lists the controller
 * units: per actuator its float state-space and float SOS controller
 * (unit_local.c) and the remote controller (unit_remote.c).
 *
 * Output over semihosting, one line per step, every number as the hex digits
 * of its IEEE-754 bits (exact, and no printf: nothing here allocates):
 *   L <step> <v bits of each local unit, in units.h order>
 *   R <period> <status> <r bits, N_R doubles>
 * then the runtime-safety replay (unit_runtime.c: saturation, anti-windup, switch requests, link loss):
 *   S <step> <v bits of each actuator's float controller through _ss_f_step_sat>
 *   K <period> <miss counter> <r bits of _link_f_update>
 * then the timing: the whole sequence again through each unit, timed with
 * SysTick.  Under QEMU with -icount the virtual clock advances by a fixed
 * amount per executed instruction, so SysTick counts instructions; a loop of
 * a known number of instructions calibrates it:
 *   C <ticks> <instructions of the calibration loop>
 *   T <unit> <ticks> <steps>
 *   END
 */
#include <stdint.h>

#include "record.h"
#include "semihost.h"
#include "units.h"

static char line[32 + 17 * (N_LOCAL_UNITS > REMOTE_N_R ? N_LOCAL_UNITS : REMOTE_N_R)];

static char *put_text(char *p, const char *s)
{
    while (*s != '\0') {
        *p++ = *s++;
    }
    return p;
}

static char *put_hex(char *p, uint64_t bits, int digits)
{
    static const char hex[] = "0123456789abcdef";
    int i;
    *p++ = ' ';
    for (i = digits - 1; i >= 0; --i) {
        *p++ = hex[(bits >> (4 * i)) & 0xFu];
    }
    return p;
}

static char *put_int(char *p, long v)
{
    char digits[24];
    int n = 0;
    unsigned long u = v < 0 ? 0ul - (unsigned long)v : (unsigned long)v;
    *p++ = ' ';
    if (v < 0) {
        *p++ = '-';
    }
    do {
        digits[n++] = (char)('0' + (int)(u % 10ul));
        u /= 10ul;
    } while (u != 0ul);
    while (n > 0) {
        *p++ = digits[--n];
    }
    return p;
}

static uint64_t float_bits(float x)
{
    union { float f; uint32_t u; } b;
    b.f = x;
    return b.u;
}

static uint64_t double_bits(double x)
{
    union { double d; uint64_t u; } b;
    b.d = x;
    return b.u;
}

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define SYST_MASK 0x00FFFFFFu

#define CALIBRATION_LOOPS 10000u
#define CALIBRATION_INSTRUCTIONS (100u * CALIBRATION_LOOPS) /* 98 nop + subs + bne per loop */

static void systick_start(void)
{
    SYST_RVR = SYST_MASK;
    SYST_CVR = 0u;
    SYST_CSR = 5u; /* enable, processor clock, no interrupt */
}

/* SysTick counts down and wraps at 2^24: elapsed ticks since start (fewer than 2^24). */
static uint32_t ticks_since(uint32_t start)
{
    return (start - SYST_CVR) & SYST_MASK;
}

static void calibration_loop(uint32_t n)
{
    __asm__ volatile("1:\n\t.rept 98\n\tnop\n\t.endr\n\tsubs %0, %0, #1\n\tbne 1b" : "+r"(n) : : "cc");
}

static void emit(char *end)
{
    *end++ = '\n';
    *end = '\0';
    semihost_write(line);
}

int main(void)
{
    double r[REMOTE_N_R];
    long j, k;
    int u;

    for (u = 0; u < N_LOCAL_UNITS; ++u) {
        local_units[u].init();
    }
    for (j = 0; j < RECORD_N_FAST; ++j) {
        char *p = put_text(line, "L");
        p = put_int(p, j);
        for (u = 0; u < N_LOCAL_UNITS; ++u) {
            p = put_hex(p, float_bits(local_units[u].step(record_e[j][local_units[u].actuator])), 8);
        }
        emit(p);
    }
    remote_unit_init();
    for (k = 0; k < RECORD_N_PERIODS; ++k) {
        const int status = remote_unit_step(record_y[k], record_d_prev[k], r);
        char *p = put_text(line, "R");
        p = put_int(p, k);
        p = put_int(p, status);
        for (u = 0; u < REMOTE_N_R; ++u) {
            p = put_hex(p, double_bits(r[u]), 16);
        }
        emit(p);
    }

    ctl_runtime_init();
    for (j = 0; j < RECORD_RT_N; ++j) {
        char *p = put_text(line, "S");
        p = put_int(p, j);
        for (u = 0; u < RECORD_N_ACT; ++u) {
            p = put_hex(p, float_bits(ctl_runtime_step(u, record_rt_switch[j], record_rt_e[j][u])), 8);
        }
        emit(p);
    }
    for (k = 0; k < RECORD_LINK_N; ++k) {
        int misses = 0;
        const float rl = ctl_runtime_link(record_link_received[k], record_link_r[k], &misses);
        char *p = put_text(line, "K");
        p = put_int(p, k);
        p = put_int(p, misses);
        p = put_hex(p, float_bits(rl), 8);
        emit(p);
    }

    systick_start();
    {
        const uint32_t t0 = SYST_CVR;
        char *p;
        calibration_loop(CALIBRATION_LOOPS);
        p = put_text(line, "C");
        p = put_int(p, (long)ticks_since(t0));
        p = put_int(p, (long)CALIBRATION_INSTRUCTIONS);
        emit(p);
    }
    for (u = 0; u < N_LOCAL_UNITS; ++u) {
        const local_unit_t *lu = &local_units[u];
        volatile float sink = 0.0f;
        uint32_t t0;
        char *p;
        lu->init();
        t0 = SYST_CVR;
        for (j = 0; j < RECORD_N_FAST; ++j) {
            sink = lu->step(record_e[j][lu->actuator]);
        }
        (void)sink;
        p = put_text(line, "T ");
        p = put_text(p, lu->name);
        p = put_int(p, (long)ticks_since(t0));
        p = put_int(p, RECORD_N_FAST);
        emit(p);
    }
    {
        uint32_t t0;
        char *p;
        remote_unit_init();
        t0 = SYST_CVR;
        for (k = 0; k < RECORD_N_PERIODS; ++k) {
            (void)remote_unit_step(record_y[k], record_d_prev[k], r);
        }
        p = put_text(line, "T ctl_remote");
        p = put_int(p, (long)ticks_since(t0));
        p = put_int(p, RECORD_N_PERIODS);
        emit(p);
    }
    semihost_write("END\n");
    return 0;
}
