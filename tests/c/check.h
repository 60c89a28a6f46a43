/*
 * The check macros of the C unit tests in tests/c/ (one test program per pure-C core; the cores
 * stay independent of each other, the tests share only this).  A failed check prints one line
 * "FAIL file:line: condition: details" and the run goes on, so one run lists every failure;
 * check_summary() prints "<n> checks, <m> failed", which the pytest wrappers look for, and gives
 * the exit status.  Header-only: each test program is a single translation unit.
 */
#ifndef TESTS_C_CHECK_H
#define TESTS_C_CHECK_H

#include <math.h>
#include <stdio.h>

/* The tally of this test program (its only mutable state). */
static struct {
    int checks, failed;
} check_tally;

#define CHECK(cond, ...)                                                                           \
    do {                                                                                           \
        ++check_tally.checks;                                                                      \
        if (!(cond)) {                                                                             \
            ++check_tally.failed;                                                                  \
            printf("FAIL %s:%d: %s: ", __FILE__, __LINE__, #cond);                                 \
            printf(__VA_ARGS__);                                                                   \
            printf("\n");                                                                          \
        }                                                                                          \
    } while (0)

#define CHECK_CLOSE(a, b, tol, what)                                                               \
    CHECK(fabs((a) - (b)) <= (tol), "%s: %.17g vs %.17g (|diff| %.3g > %.3g)", what, (double)(a), \
          (double)(b), fabs((double)(a) - (double)(b)), (double)(tol))

/* Prints the tally; the exit status of main: 0 if every check passed. */
static int check_summary(void)
{
    printf("%d checks, %d failed\n", check_tally.checks, check_tally.failed);
    return check_tally.failed == 0 ? 0 : 1;
}

#endif
