/* wristemg: build fix for the liblsl 1.13 sources vendored by the lsl-sys crate.
 *
 * Since glibc 2.34, <pthread.h> under _GNU_SOURCE defines PTHREAD_STACK_MIN as a call to
 * sysconf(), and lslboost's boost/thread/pthread/thread_data.hpp tests it in `#if
 * PTHREAD_STACK_MIN > 0`, which the preprocessor cannot evaluate. This directory is put on the C
 * and C++ include path (CPATH, set in .cargo/config.toml), so this file shadows glibc's header of
 * the same name and gives the per-architecture constant that glibc used before 2.34. */
#ifndef PTHREAD_STACK_MIN
#include <bits/pthread_stack_min.h>
#endif
