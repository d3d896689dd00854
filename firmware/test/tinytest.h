/* A tiny assert framework: CHECK records a failure and goes on; RUN prints a summary line. */
#ifndef TINYTEST_H
#define TINYTEST_H
#include <stdio.h>
static int tt_failures, tt_checks;
#define CHECK(cond) do { tt_checks++; if (!(cond)) { tt_failures++; \
    printf("  FAIL %s:%d: %s\n", __FILE__, __LINE__, #cond); } } while (0)
#define CHECK_EQ(a, b) do { long long _a = (long long)(a), _b = (long long)(b); tt_checks++; \
    if (_a != _b) { tt_failures++; printf("  FAIL %s:%d: %s == %s (%lld != %lld)\n", \
    __FILE__, __LINE__, #a, #b, _a, _b); } } while (0)
#define RUN(fn) do { int _f = tt_failures; fn(); printf("%s %s\n", tt_failures == _f ? "ok  " : "FAIL", #fn); } while (0)
#define TT_DONE() (printf("%d checks, %d failures\n", tt_checks, tt_failures), tt_failures ? 1 : 0)
#endif
