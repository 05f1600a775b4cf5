/* Test harness for the runtime-safety block of the generated local header (tests/test_runtime_c.py).
 *
 * Compiled like harness.c (-std=c99 -Wall -Wextra -Werror -pedantic, -DHARNESS_PREFIX, -DHARNESS_UPREFIX,
 * -DHARNESS_LOCAL_H).  Numbers in and out are C99 hex floats.
 *   runtime_harness local   stdin: n_steps, then per step "switch e_1 .. e_N": switch = 1 requests a
 *                           bumpless switch (to the same controllers) before the step; stdout per step
 *                           and actuator: v (double), v (float) of _ss_step_sat
 *   runtime_harness link    stdin: n_steps, then per step "received r"; stdout: r (double), r (float)
 *   runtime_harness remote  (with -DHARNESS_REMOTE_H) stdin: n_periods, then per period
 *                           "op d y_1 .. y_NY ra_1 .. ra_NR": op 0 = _remote_step then _remote_limit,
 *                           op 1 = _remote_reinit(y, d, ra) then _remote_output and _remote_limit;
 *                           stdout per period: status, r_1 .. r_NR
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include HARNESS_LOCAL_H
#ifdef HARNESS_REMOTE_H
#include HARNESS_REMOTE_H
#endif

#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)
#define P(x) CAT(HARNESS_PREFIX, x)
#define U(x) CAT(HARNESS_UPREFIX, x)
#define N_ACT U(_LOCAL_N_ACTUATORS)

static double read_number(void)
{
    char buf[128];
    if (scanf("%127s", buf) != 1) {
        fprintf(stderr, "runtime_harness: unexpected end of input\n");
        exit(2);
    }
    return strtod(buf, NULL);
}

static void run_local(void)
{
    P(_local_ss_state_t) ss[N_ACT];
    P(_local_ss_f_state_t) ssf[N_ACT];
    double v_prev[N_ACT];
    float v_prev_f[N_ACT];
    int a, k;
    const int n = (int)read_number();
    for (a = 0; a < N_ACT; ++a) {
        P(_local_ss_init)(&ss[a]);
        P(_local_ss_f_init)(&ssf[a]);
        v_prev[a] = 0.0;
        v_prev_f[a] = 0.0f;
    }
    for (k = 0; k < n; ++k) {
        const int sw = (int)read_number();
        for (a = 0; a < N_ACT; ++a) {
            const double e = read_number();
            if (sw) {
                P(_local_ss_switch)(P(_local_ss_table)[a], P(_local_rt_table)[a], &ss[a], v_prev[a], e);
                P(_local_ss_f_switch)(P(_local_ss_f_table)[a], P(_local_rt_f_table)[a], &ssf[a], v_prev_f[a], (float)e);
            }
            v_prev[a] = P(_local_ss_step_sat)(P(_local_ss_table)[a], P(_local_rt_table)[a], &ss[a], e);
            v_prev_f[a] = P(_local_ss_f_step_sat)(P(_local_ss_f_table)[a], P(_local_rt_f_table)[a], &ssf[a], (float)e);
            printf("%a %a%c", v_prev[a], (double)v_prev_f[a], a + 1 == N_ACT ? '\n' : ' ');
        }
    }
}

static void run_link(void)
{
    P(_local_link_t) l;
    P(_local_link_f_t) lf;
    int k;
    const int n = (int)read_number();
    P(_local_link_init)(&l);
    P(_local_link_f_init)(&lf);
    for (k = 0; k < n; ++k) {
        const int received = (int)read_number();
        const double r = read_number();
        const double out = P(_local_link_update)(&l, received, r);
        const float out_f = P(_local_link_f_update)(&lf, received, (float)r);
        printf("%d %a %a\n", l.misses, out, (double)out_f);
    }
}

#ifdef HARNESS_REMOTE_H
#define NY U(_REMOTE_N_Y)
#define NR U(_REMOTE_N_R)

static void run_remote(void)
{
    P(_remote_state_t) st;
    double y[NY];
    double ra[NR];
    double r[NR];
    int k, i;
    const int n = (int)read_number();
    P(_remote_init)(&st);
    for (k = 0; k < n; ++k) {
        int status;
        const int op = (int)read_number();
        const int d = (int)read_number();
        for (i = 0; i < NY; ++i) {
            y[i] = read_number();
        }
        for (i = 0; i < NR; ++i) {
            ra[i] = read_number();
            r[i] = 0.0;
        }
        if (op == 0) {
            status = P(_remote_step)(&st, y, d, r);
        } else {
            status = P(_remote_reinit)(&st, y, d, ra);
            if (status == 0) {
                P(_remote_output)(&st, y, r);
            }
        }
        if (status == 0) {
            P(_remote_limit)(&st, r);
        }
        printf("%d", status);
        for (i = 0; i < NR; ++i) {
            printf(" %a", r[i]);
        }
        printf("\n");
    }
}
#endif

int main(int argc, char **argv)
{
    if (argc != 2) {
        fprintf(stderr, "usage: runtime_harness local|link\n");
        return 2;
    }
    if (strcmp(argv[1], "local") == 0) {
        run_local();
        return 0;
    }
    if (strcmp(argv[1], "link") == 0) {
        run_link();
        return 0;
    }
#ifdef HARNESS_REMOTE_H
    if (strcmp(argv[1], "remote") == 0) {
        run_remote();
        return 0;
    }
#endif
    fprintf(stderr, "runtime_harness: unknown mode %s\n", argv[1]);
    return 2;
}
