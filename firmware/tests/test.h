/* A minimal test runner: each case is a function; CHECK stops the case at the first failure. */
#ifndef RAESS_TEST_H
#define RAESS_TEST_H

#include <stdio.h>

extern int test_failed_flag;

void test_fail(const char *file, int line, const char *what);
void test_run(const char *name, void (*fn)(void));
/* Record one case whose outcome is already known (used for table-driven vectors). */
void test_record(const char *name, const char *error);

#define CHECK(cond)                                                                            \
    do {                                                                                       \
        if (!(cond)) {                                                                         \
            test_fail(__FILE__, __LINE__, #cond);                                              \
            return;                                                                            \
        }                                                                                      \
    } while (0)

#define RUN(fn) test_run(#fn, fn)

void suite_slcan(void);
void suite_e2e(void);
void suite_cfg(void);
void suite_app(void);
void suite_vectors(void);

#endif /* RAESS_TEST_H */
