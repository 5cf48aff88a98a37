/* A minimal test harness: CHECK records a failure with its line and goes on. */
#ifndef STEWART_TEST_CHECK_H
#define STEWART_TEST_CHECK_H
#include <math.h>
#include <stdio.h>

static int check_failures = 0;
static int check_count = 0;

#define CHECK(cond) do { ++check_count; if (!(cond)) { ++check_failures; \
    fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond); } } while (0)

#define CHECK_NEAR(a, b, tol) do { ++check_count; const double a_ = (a), b_ = (b); \
    if (!(fabs(a_ - b_) <= (tol))) { ++check_failures; \
    fprintf(stderr, "%s:%d: CHECK_NEAR failed: %s = %.17g, %s = %.17g, tol %g\n", \
            __FILE__, __LINE__, #a, a_, #b, b_, (double)(tol)); } } while (0)

#define CHECK_STATUS(call, expected) do { ++check_count; const int s_ = (call); \
    if (s_ != (expected)) { ++check_failures; \
    fprintf(stderr, "%s:%d: %s returned %d, expected %s (%d)\n", __FILE__, __LINE__, \
            #call, s_, #expected, (int)(expected)); } } while (0)

static int check_report(const char *name)
{
    printf("%s: %d checks, %d failed\n", name, check_count, check_failures);
    return check_failures ? 1 : 0;
}
#endif
