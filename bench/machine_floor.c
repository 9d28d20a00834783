/* The machine floor loop of bench/machine_floor.py in C: wakes on absolute CLOCK_MONOTONIC deadlines
 * every period/polls for `seconds`, at SCHED_FIFO `priority` (0: normal) with memory locked, and prints
 * each wake-up time [ns] since the loop's origin, one per line. Usage: machine_floor SECONDS PRIORITY POLLS */
#include <sched.h>
#include <stdio.h>
#include <stdlib.h>
#include <sys/mman.h>
#include <time.h>

static long long ns(const struct timespec *t) { return t->tv_sec * 1000000000LL + t->tv_nsec; }

int main(int argc, char **argv) {
    if (argc != 4) { fprintf(stderr, "usage: machine_floor SECONDS PRIORITY POLLS\n"); return 2; }
    double seconds = atof(argv[1]);
    int priority = atoi(argv[2]), polls = atoi(argv[3]);
    if (seconds <= 0 || seconds > 600 || polls < 1 || polls > 100) { fprintf(stderr, "bad arguments\n"); return 2; }
    if (priority > 0) {
        struct sched_param p = {.sched_priority = priority};
        if (sched_setscheduler(0, SCHED_FIFO, &p) != 0) perror("sched_setscheduler");
        if (mlockall(MCL_CURRENT | MCL_FUTURE) != 0) perror("mlockall");
    }
    long long poll_ns = 1000000LL / polls, n = (long long)(seconds * 1e9) / poll_ns;
    long long *wakes = malloc(sizeof(long long) * (size_t)n);
    if (!wakes) return 1;
    struct timespec origin, target, now;
    clock_gettime(CLOCK_MONOTONIC, &origin);
    for (long long i = 1; i < n; i++) {
        long long t = ns(&origin) + i * poll_ns;
        target.tv_sec = t / 1000000000LL;
        target.tv_nsec = t % 1000000000LL;
        clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &target, NULL);
        clock_gettime(CLOCK_MONOTONIC, &now);
        wakes[i - 1] = ns(&now) - ns(&origin);
    }
    for (long long i = 0; i < n - 1; i++) printf("%lld\n", wakes[i]);
    free(wakes);
    return 0;
}
