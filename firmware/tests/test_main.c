#include <stdlib.h>

#include "test.h"

int test_failed_flag;
static int g_passed;
static int g_failed;

void test_fail(const char *file, int line, const char *what)
{
    fprintf(stderr, "  %s:%d: CHECK(%s) failed\n", file, line, what);
    test_failed_flag = 1;
}

void test_record(const char *name, const char *error)
{
    if (error) {
        fprintf(stderr, "FAIL %s: %s\n", name, error);
        g_failed++;
    } else {
        g_passed++;
    }
}

void test_run(const char *name, void (*fn)(void))
{
    test_failed_flag = 0;
    fn();
    test_record(name, test_failed_flag ? "see above" : NULL);
}

int main(void)
{
    suite_slcan();
    suite_e2e();
    suite_cfg();
    suite_app();
    suite_vectors();
    printf("%d passed, %d failed\n", g_passed, g_failed);
    return g_failed ? EXIT_FAILURE : EXIT_SUCCESS;
}
