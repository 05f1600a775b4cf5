/* Harness for the buffered policy's slave buffer in the generated local header (tests/test_policies.py).
 *
 * Compiled like harness.c (-DHARNESS_PREFIX, -DHARNESS_UPREFIX, -DHARNESS_LOCAL_H) for a buffered design.
 * stdin: n_ticks, then per T0 tick "freeze arrived r" (freeze, arrived: 0/1; r a C99 hex float);
 * stdout per tick: "status r_used" (status: receive's return value, 0 when nothing arrived).
 */
#include <stdio.h>
#include <stdlib.h>

#include HARNESS_LOCAL_H

#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)
#define P(x) CAT(HARNESS_PREFIX, x)

int main(void)
{
    P(_local_buffer_t) b;
    int n, k;
    if (scanf("%d", &n) != 1) {
        return 2;
    }
    P(_local_buffer_init)(&b);
    for (k = 0; k < n; ++k) {
        int freeze, arrived, status = 0;
        char buf[128];
        if (scanf("%d %d %127s", &freeze, &arrived, buf) != 3) {
            return 2;
        }
        if (freeze) {
            P(_local_buffer_freeze)(&b);
        }
        if (arrived) {
            status = P(_local_buffer_receive)(&b, strtod(buf, NULL));
        }
        printf("%d %a\n", status, P(_local_buffer_step)(&b));
    }
    return 0;
}
