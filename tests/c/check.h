/* Tiny assertion helpers for the C tests: print the library's last error on failure. */
#ifndef MPG_TEST_CHECK_H
#define MPG_TEST_CHECK_H
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "mpg.h"

static int g_failures = 0;

static void print_last_error(void) {
    char msg[MPG_ERROR_MESSAGE_MAX];
    size_t n = 0;
    mpg_last_error_message(msg, sizeof msg, &n);
    fprintf(stderr, "    last error: %s\n", msg);
}

#define CHECK(cond)                                                            \
    do {                                                                       \
        if (!(cond)) {                                                         \
            fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__,   \
                    #cond);                                                    \
            print_last_error();                                                \
            g_failures++;                                                      \
        }                                                                      \
    } while (0)

#define CHECK_OK(call) CHECK((call) == MPG_STATUS_OK)
#define CHECK_STATUS(call, want) CHECK((call) == (want))

/* The last error message must be non-empty and contain `needle`. */
static int last_error_contains(const char *needle) {
    char msg[MPG_ERROR_MESSAGE_MAX];
    size_t n = 0;
    if (mpg_last_error_message(msg, sizeof msg, &n) != MPG_STATUS_OK) return 0;
    return n > 0 && strstr(msg, needle) != NULL;
}

#endif
