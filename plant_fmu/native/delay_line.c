/*
 * delay_line.c: the plants' transport delay, a ring buffer of the input's changes
 * (time, value) over the last delay L; plant_fmu/simulator.py DelayLine is the
 * specification. Included by the linear and the nonlinear plant's model.c after they
 * define DELAY_CAPACITY and TIME_TOLERANCE (each plant one compilation unit: its
 * functions are static). Plain fixed-size data, so a saved FMU state is a byte copy.
 */
#ifndef DELAY_LINE_C
#define DELAY_LINE_C

#include <math.h>
#include <stdio.h>

typedef struct {
    int head, count;                /* ring buffer of (time, value) changes */
    double times[DELAY_CAPACITY];   /* s; the first entry is -inf (the input before t0) */
    double values[DELAY_CAPACITY];  /* the input's unit (kg/s) */
} DelayLine;

/* Before the first input: one entry, 0 since -inf. */
static void dl_reset(DelayLine *d) {
    d->count = 1;
    d->head = 0;
    d->times[0] = -INFINITY;
    d->values[0] = 0.0;
}

/* The slot of the i-th entry (0: the oldest held). */
static int dl_at(const DelayLine *d, int i) { return (d->head + i) % DELAY_CAPACITY; }

/* The input at t - L [s], right-continuous. */
static double dl_value(const DelayLine *d, double L, double t) {
    double s = t - L + TIME_TOLERANCE;
    for (int i = d->count - 1; i >= 0; i--)
        if (d->times[dl_at(d, i)] <= s) return d->values[dl_at(d, i)];
    return d->values[dl_at(d, 0)];
}

/* Hold value from t [s] on; 0, or 1 if the line is full. */
static int dl_hold(DelayLine *d, double t, double value) {
    int last = dl_at(d, d->count - 1);
    if (fabs(t - d->times[last]) <= TIME_TOLERANCE) {
        d->values[last] = value;       /* re-set at the same instant: the last write wins */
        if (d->count > 1 && d->values[dl_at(d, d->count - 2)] == value) d->count--;
    } else if (value != d->values[last]) {
        if (d->count == DELAY_CAPACITY) return 1;
        d->times[dl_at(d, d->count)] = t;
        d->values[dl_at(d, d->count)] = value;
        d->count++;
    }
    return 0;
}

/* Drop the changes that no longer act after t [s] (older than t - L). */
static void dl_forget_before(DelayLine *d, double L, double t) {
    double horizon = t - L - TIME_TOLERANCE;
    while (d->count > 1 && d->times[dl_at(d, 1)] <= horizon) {
        d->head = (d->head + 1) % DELAY_CAPACITY;
        d->count--;
    }
}

/* The next time in (lo, hi) [s] where the delayed input changes, after entry *k (which
 * it advances), or hi. */
static double dl_next_change(const DelayLine *d, double L, int *k, double lo, double hi) {
    while (*k < d->count) {
        double te = d->times[dl_at(d, *k)] + L;
        (*k)++;
        if (lo < te && te < hi) return te;
    }
    return hi;
}

/* What dl_hold can change (the count, the head and the last two entries), kept so that a
 * refused step can undo its hold. */
typedef struct {
    int head, count;
    double times[2], values[2];
} DelayLineMark;

static void dl_mark(const DelayLine *d, DelayLineMark *mark) {
    mark->count = d->count;
    mark->head = d->head;
    for (int i = 0; i < 2; i++) {
        int j = d->count - 1 - i >= 0 ? dl_at(d, d->count - 1 - i) : dl_at(d, 0);
        mark->times[i] = d->times[j];
        mark->values[i] = d->values[j];
    }
}

static void dl_undo(DelayLine *d, const DelayLineMark *mark) {
    d->count = mark->count;
    d->head = mark->head;
    for (int i = 0; i < 2 && mark->count - 1 - i >= 0; i++) {
        int j = dl_at(d, mark->count - 1 - i);
        d->times[j] = mark->times[i];
        d->values[j] = mark->values[i];
    }
}

/* Check a delay line from a saved state: within its capacity, non-decreasing times, every
 * value within |value| <= 1 kg/s (the bound of u). 0, or nonzero with `why` naming the
 * field (the Python build's words). */
static int dl_check(const DelayLine *d, char *why, size_t why_size) {
    if (d->count < 1 || d->count > DELAY_CAPACITY || d->head < 0 || d->head >= DELAY_CAPACITY) {
        snprintf(why, why_size, "core.delay_line: %d entries from %d is not within its capacity "
                 "%d", d->count, d->head, DELAY_CAPACITY);
        return 1;
    }
    for (int i = 0; i < d->count; i++) {
        double ti = d->times[dl_at(d, i)], ui = d->values[dl_at(d, i)];
        if (ti != ti || ti == INFINITY || (i > 0 && ti < d->times[dl_at(d, i - 1)])) {
            snprintf(why, why_size, "core.delay_times is not a non-decreasing list of times");
            return 1;
        }
        if (!(fabs(ui) <= 1.0)) {
            snprintf(why, why_size, "core.delay_values: %g kg/s is beyond the bound of u, 1 kg/s",
                     ui);
            return 1;
        }
    }
    return 0;
}

#endif /* DELAY_LINE_C */
