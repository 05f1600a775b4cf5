/* Test harness for the generated maglevctl headers (tests/test_codegen_c.py).
 *
 * Compiled with -std=c99 -Wall -Wextra -Werror -pedantic and
 *   -DHARNESS_PREFIX=<plant id> -DHARNESS_UPREFIX=<PLANT ID>
 *   -DHARNESS_LOCAL_H='"<plant id>_local.h"' [-DHARNESS_REMOTE_H='"<plant id>_remote.h"']
 *
 * Modes (all numbers in and out are C99 hex floats, exact):
 *   harness dump     every coefficient table, one "name i j value" per line
 *   harness local    stdin: n_steps, then n_steps lines of N_ACTUATORS errors e;
 *                    stdout per step and actuator: ss, sos, ss_f, sos_f outputs
 *   harness remote   stdin: n_steps, then n_steps lines "d_prev y_1 .. y_NY";
 *                    stdout per step: status, then r_1 .. r_NR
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
#define MAX_ORDER U(_LOCAL_MAX_ORDER)
#define MAX_SECTIONS U(_LOCAL_MAX_SECTIONS)

static double read_number(void)
{
    char buf[128];
    if (scanf("%127s", buf) != 1) {
        fprintf(stderr, "harness: unexpected end of input\n");
        exit(2);
    }
    return strtod(buf, NULL);
}

static void dump_local(void)
{
    int a, i, j;
    for (a = 0; a < N_ACT; ++a) {
        const P(_local_ss_t) *c = P(_local_ss_table)[a];
        const P(_local_ss_f_t) *cf = P(_local_ss_f_table)[a];
        const P(_local_sos_t) *s = P(_local_sos_table)[a];
        const P(_local_sos_f_t) *sf = P(_local_sos_f_table)[a];
        printf("order %d 0 %d\n", a, c->order);
        printf("sections %d 0 %d\n", a, s->n_sections);
        for (i = 0; i < MAX_ORDER; ++i) {
            for (j = 0; j < MAX_ORDER; ++j) {
                printf("A %d %d %a\n", a, i * MAX_ORDER + j, c->A[i][j]);
                printf("A_f %d %d %a\n", a, i * MAX_ORDER + j, (double)cf->A[i][j]);
            }
            printf("B %d %d %a\n", a, i, c->B[i]);
            printf("B_f %d %d %a\n", a, i, (double)cf->B[i]);
            printf("C %d %d %a\n", a, i, c->C[i]);
            printf("C_f %d %d %a\n", a, i, (double)cf->C[i]);
        }
        printf("D %d 0 %a\n", a, c->D);
        printf("D_f %d 0 %a\n", a, (double)cf->D);
        for (i = 0; i < MAX_SECTIONS; ++i) {
            for (j = 0; j < 5; ++j) {
                printf("sos %d %d %a\n", a, i * 5 + j, s->sos[i][j]);
                printf("sos_f %d %d %a\n", a, i * 5 + j, (double)sf->sos[i][j]);
            }
        }
    }
    printf("T0 0 0 %a\n", P(_local_T0));
}

static void run_local(void)
{
    P(_local_ss_state_t) ss[N_ACT];
    P(_local_sos_state_t) sos[N_ACT];
    P(_local_ss_f_state_t) ssf[N_ACT];
    P(_local_sos_f_state_t) sosf[N_ACT];
    int a, k;
    const int n = (int)read_number();
    for (a = 0; a < N_ACT; ++a) {
        P(_local_ss_init)(&ss[a]);
        P(_local_sos_init)(&sos[a]);
        P(_local_ss_f_init)(&ssf[a]);
        P(_local_sos_f_init)(&sosf[a]);
    }
    for (k = 0; k < n; ++k) {
        for (a = 0; a < N_ACT; ++a) {
            const double e = read_number();
            const double v1 = P(_local_ss_step)(P(_local_ss_table)[a], &ss[a], e);
            const double v2 = P(_local_sos_step)(P(_local_sos_table)[a], &sos[a], e);
            const double v3 = (double)P(_local_ss_f_step)(P(_local_ss_f_table)[a], &ssf[a], (float)e);
            const double v4 = (double)P(_local_sos_f_step)(P(_local_sos_f_table)[a], &sosf[a], (float)e);
            printf("%a %a %a %a%c", v1, v2, v3, v4, a + 1 == N_ACT ? '\n' : ' ');
        }
    }
}

#ifdef HARNESS_REMOTE_H
#define NPSI U(_REMOTE_N_PSI)
#define NY U(_REMOTE_N_Y)
#define NR U(_REMOTE_N_R)
#define ND U(_REMOTE_N_DELAYS)

static void dump_remote(void)
{
    int k, i, j;
    printf("N 0 0 %d\n", U(_REMOTE_N));
    printf("integral 0 0 %d\n", U(_REMOTE_INTEGRAL));
    printf("initial_delay 0 0 %d\n", U(_REMOTE_INITIAL_DELAY));
    printf("rT0 0 0 %a\n", P(_remote_T0));
    printf("rT 0 0 %a\n", P(_remote_T));
    printf("theta 0 0 %a\n", P(_remote_theta));
    for (k = 0; k < ND; ++k) {
        printf("delays %d 0 %d\n", k, P(_remote_delays)[k]);
        printf("probabilities %d 0 %a\n", k, P(_remote_probabilities)[k]);
        for (i = 0; i < NPSI; ++i) {
            for (j = 0; j < NPSI; ++j) {
                printf("A_star %d %d %a\n", k, i * NPSI + j, P(_remote_A_star)[k][i][j]);
            }
            for (j = 0; j < NR; ++j) {
                printf("B_star %d %d %a\n", k, i * NR + j, P(_remote_B_star)[k][i][j]);
            }
            for (j = 0; j < NY; ++j) {
                printf("L %d %d %a\n", k, i * NY + j, P(_remote_L)[k][i][j]);
            }
        }
    }
    for (i = 0; i < NR; ++i) {
        for (j = 0; j < U(_REMOTE_N_F_COLS); ++j) {
            printf("F 0 %d %a\n", i * U(_REMOTE_N_F_COLS) + j, P(_remote_F)[i][j]);
        }
    }
    for (i = 0; i < NY; ++i) {
        for (j = 0; j < NPSI; ++j) {
            printf("Cy 0 %d %a\n", i * NPSI + j, P(_remote_C)[i][j]);
        }
    }
}

static void run_remote(void)
{
    P(_remote_state_t) st;
    double y[NY];
    double r[NR];
    int k, i;
    const int n = (int)read_number();
    P(_remote_init)(&st);
    for (k = 0; k < n; ++k) {
        int status;
        const int d = (int)read_number();
        for (i = 0; i < NY; ++i) {
            y[i] = read_number();
        }
        for (i = 0; i < NR; ++i) {
            r[i] = 0.0;
        }
        status = P(_remote_step)(&st, y, d, r);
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
        fprintf(stderr, "usage: harness dump|local|remote\n");
        return 2;
    }
    if (strcmp(argv[1], "dump") == 0) {
        dump_local();
#ifdef HARNESS_REMOTE_H
        dump_remote();
#endif
        return 0;
    }
    if (strcmp(argv[1], "local") == 0) {
        run_local();
        return 0;
    }
#ifdef HARNESS_REMOTE_H
    if (strcmp(argv[1], "remote") == 0) {
        run_remote();
        return 0;
    }
#endif
    fprintf(stderr, "harness: unknown mode %s\n", argv[1]);
    return 2;
}
