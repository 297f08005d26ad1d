/* A control for the two-thread benchmark: what two threads of one process gain on this
 * machine when each works on its own data and they meet once per cycle, as our engine's
 * threads do (benchmarks/README.md, "Run AE").
 *
 *     gcc -O2 -march=native -pthread -o control_barrier benchmarks/control_barrier.c -lm
 *     ./control_barrier 1     # one thread
 *     ./control_barrier 2     # two threads, never meeting
 *     ./control_barrier 3     # two threads, meeting (spin barrier) after every cycle
 *
 * Prints the wall time (s) and the cycles per second summed over the threads; the ratio
 * of mode 3's to mode 1's is the control's two-thread gain. A cycle is a gather over a
 * private 1.5 MiB array (indices close to sequential, like a spatially sorted packing's
 * pairs) with a square root per element and a store, ~190 us on the AMD EPYC guest: about
 * a two-thread W1 cycle. The barrier is the engine's: an acquire load spinning with
 * `pause` on a counter the other thread stores with release.
 */
#define _GNU_SOURCE
#include <math.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#define N (1 << 16)                   /* elements per thread: 3 doubles + 1 index each */
static const long CYCLES = 15000;
static int mode;
static _Alignas(64) _Atomic long arrived[2][8];    /* one cache line per thread */

typedef struct { int me; double *x; int *idx; double sum; } work_t;

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

static void cycle(work_t *w) {
    double s = 0.0;
    for (int k = 0; k < N; k++) {
        int i = w->idx[k];
        double d = w->x[3 * i] - w->x[3 * i + 1];
        double r = sqrt(d * d + 1e-3);
        s += r;
        w->x[3 * i + 2] += 1e-9 * r;
    }
    w->sum += s;
}

static void *run(void *p) {
    work_t *w = p;
    for (long c = 0; c < CYCLES; c++) {
        cycle(w);
        if (mode == 3) {
            atomic_store_explicit(&arrived[w->me][0], c + 1, memory_order_release);
            while (atomic_load_explicit(&arrived[1 - w->me][0], memory_order_acquire) < c + 1)
                __builtin_ia32_pause();
        }
    }
    return NULL;
}

int main(int argc, char **argv) {
    if (argc != 2 || (mode = atoi(argv[1])) < 1 || mode > 3) {
        fprintf(stderr, "usage: %s 1|2|3 (one thread; two apart; two meeting per cycle)\n",
                argv[0]);
        return 2;
    }
    int nt = mode == 1 ? 1 : 2;
    work_t w[2];
    pthread_t th[2];
    for (int t = 0; t < nt; t++) {
        w[t].me = t;
        w[t].sum = 0.0;
        w[t].x = malloc(sizeof(double) * 3 * N);
        w[t].idx = malloc(sizeof(int) * N);
        if (!w[t].x || !w[t].idx) { fprintf(stderr, "out of memory\n"); return 1; }
        srand(t + 1);
        for (int i = 0; i < 3 * N; i++) w[t].x[i] = rand() / (double)RAND_MAX;
        for (int k = 0; k < N; k++) w[t].idx[k] = (k + rand() % 64) % N;
    }
    double t0 = now();
    for (int t = 0; t < nt; t++) pthread_create(&th[t], NULL, run, &w[t]);
    for (int t = 0; t < nt; t++) pthread_join(th[t], NULL);
    double wall = now() - t0;
    printf("%.4f %.4e\n", wall, nt * CYCLES / wall);
    return w[0].sum < 0.0;            /* (keeps the work from being optimized away) */
}
