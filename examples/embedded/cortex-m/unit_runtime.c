/* The runtime-safety functions of the generated local header as one unit (float variants):
 * saturation with anti-windup (_ss_f_step_sat), the switch request (_ss_f_switch, bumpless, here
 * to the same controllers) and one slave's link to the remote level (_link_f_update: miss counter,
 * hold, ramp, blend).  main.c replays check.py's runtime sequences through it.
 *
 *   -DPREFIX=triple_maglev -DUNIT=ctl_runtime
 */
#include "unit.h"
#include LOCAL_H

#define N_ACT ((int)(sizeof(P(_local_ss_f_table)) / sizeof(P(_local_ss_f_table)[0])))

static P(_local_ss_f_state_t) state[sizeof(P(_local_ss_f_table)) / sizeof(P(_local_ss_f_table)[0])];
static float v_prev[sizeof(P(_local_ss_f_table)) / sizeof(P(_local_ss_f_table)[0])];
static P(_local_link_f_t) link;

void U(_init)(void);
float U(_step)(int a, int switch_request, float e);
float U(_link)(int received, float r, int *misses);

/** Zero every controller state and the last outputs; the link connected at r = 0. */
void U(_init)(void)
{
    int a;
    for (a = 0; a < N_ACT; ++a) {
        P(_local_ss_f_init)(&state[a]);
        v_prev[a] = 0.0f;
    }
    P(_local_link_f_init)(&link);
}

/** One T0 step of actuator a's controller with saturation and anti-windup, after a switch request if asked. */
float U(_step)(int a, int switch_request, float e)
{
    if (switch_request) {
        P(_local_ss_f_switch)(P(_local_ss_f_table)[a], P(_local_rt_f_table)[a], &state[a], v_prev[a], e);
    }
    v_prev[a] = P(_local_ss_f_step_sat)(P(_local_ss_f_table)[a], P(_local_rt_f_table)[a], &state[a], e);
    return v_prev[a];
}

/** One remote period of the slave's link: a packet (received = 1) or a miss; returns the reference. */
float U(_link)(int received, float r, int *misses)
{
    const float out = P(_local_link_f_update)(&link, received, r);
    *misses = link.misses;
    return out;
}
