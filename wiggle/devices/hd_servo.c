/*
 * The OpenHaptics servo callback of wiggle, in C: it runs on the HD scheduler's thread every
 * servo tick and never waits for the Python interpreter (HDF5 writes, the live view, a
 * viewer or the garbage collector cannot stall it).
 *
 * Built at install time with the system compiler (setup.py; an optional extension: without
 * a compiler wiggle falls back to its ctypes callback, the same rules in Python). It links
 * against nothing: Python hands it the addresses of libHD's functions, so it needs no
 * OpenHaptics headers or library to build. Python loads it with ctypes and schedules
 * wg_servo_callback with hdScheduleAsynchronous(wg_servo_callback, &state, priority).
 *
 * Exchange with Python, lock-free (a lock the loop holds would delay a servo tick):
 *   - the commanded force: a seqlock written by Python (seq odd while writing), read here;
 *     a torn read is retried, and after 4 tries the previous command is kept;
 *   - the newest sample (tick, position mm, buttons, host time): a seqlock written here;
 *   - force warnings: a ring written here (count, code, tick, time), read by Python;
 *   - one fatal error code, written once before the callback ends.
 *
 * Error policy (OpenHaptics' hduError.cpp, hduIsForceError: HD_WARM_MOTORS,
 * HD_EXCEEDED_MAX_FORCE, HD_EXCEEDED_MAX_FORCE_IMPULSE, HD_EXCEEDED_MAX_VELOCITY,
 * HD_FORCE_ERROR are force errors; the SDK examples end the servo callback only for the
 * others: communication, timer, scheduler, device faults):
 *   - a force error zeroes the force for the tick it is found in; the force stays off until
 *     no force error came for clear_ticks (warm motors: warm_clear_ticks) and then ramps back
 *     in at ramp_step per tick;
 *   - any other error: zero force in that frame (or, found after hdEndFrame, in one more
 *     frame on the next tick: a second frame in one tick breaks HD_ONE_FRAME_LIMIT), the
 *     code is stored and the callback ends (HD_CALLBACK_DONE).
 * The force ramps in at start and out when Python sets stop (ramped_out = 1 once it is 0):
 * never a step. |f| is always clamped to force_limit (the device's continuous force).
 *
 * Units: positions in mm (the OpenHaptics boundary), forces in N, times in s.
 * Timing: every tick's start time and callback duration go into a ring (benchmarks).
 */
#define _POSIX_C_SOURCE 200809L /* clock_gettime under -std=c11 */
#include <math.h>
#include <stdint.h>
#include <string.h>
#include <time.h>

/* hdDefines.h (OpenHaptics 3.x) */
typedef unsigned int HHD;
typedef unsigned int HDenum;
typedef unsigned int HDerror;
typedef struct {
    HDerror errorCode;
    int internalErrorCode;
    HHD hHD;
} HDErrorInfo;
#define HD_SUCCESS 0x0000
#define HD_CURRENT_BUTTONS 0x2000
#define HD_CURRENT_POSITION 0x2050
#define HD_CURRENT_FORCE 0x2700
#define HD_WARM_MOTORS 0x0200
#define HD_FORCE_ERROR 0x0204
#define HD_CALLBACK_DONE 0
#define HD_CALLBACK_CONTINUE 1

typedef void (*frame_fn)(HHD);
typedef void (*getd_fn)(HDenum, double *);
typedef void (*geti_fn)(HDenum, int *);
typedef void (*setd_fn)(HDenum, const double *);
typedef HDErrorInfo (*error_fn)(void);

#define WG_WARNINGS 256
#define WG_TIMING 65536

/* The layout is mirrored field by field by _ServoState in openhaptics.py. */
typedef struct {
    /* set by Python before scheduling */
    frame_fn begin_frame, end_frame;
    getd_fn get_doublev;
    geti_fn get_integerv;
    setd_fn set_doublev;
    error_fn get_error;
    uint32_t handle;
    uint32_t clear_ticks, warm_clear_ticks;
    uint32_t pad0;
    double force_limit; /* N */
    double ramp_step;   /* gain per tick */
    /* command from Python */
    volatile uint32_t cmd_seq;
    uint32_t pad1;
    volatile double cmd_force[3]; /* N, device frame */
    volatile int32_t stop;
    /* sample for Python */
    volatile uint32_t smp_seq;
    volatile uint64_t tick;
    volatile double pos_mm[3];
    volatile int32_t buttons;
    uint32_t pad2;
    volatile double t_host; /* CLOCK_MONOTONIC, s */
    /* state */
    double gain;
    double last_cmd[3];
    uint32_t quiet;
    int32_t warm;
    volatile int32_t final_zero_frame;
    volatile int32_t done;
    volatile uint32_t fatal_code;
    volatile int32_t fatal_internal;
    volatile int32_t ramped_out;
    uint32_t pad3;
    volatile uint64_t clamped;
    /* force warnings */
    volatile uint64_t n_warnings;
    volatile uint32_t warn_code[WG_WARNINGS];
    volatile double warn_time[WG_WARNINGS];
    /* timing */
    volatile uint64_t n_timing;
    volatile double tick_start[WG_TIMING];
    volatile float tick_duration[WG_TIMING];
} wg_servo;

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static int is_force_error(HDerror code)
{
    return code >= HD_WARM_MOTORS && code <= HD_FORCE_ERROR;
}

/* Pop the error stack (most recent first, at most 32): 2 = a fatal error (its code in
   *fatal), 1 = force errors only (each recorded as a warning), 0 = none. */
static int drain_errors(wg_servo *s, double t, uint32_t *fatal, int32_t *internal, int *warm)
{
    int worst = 0;
    for (int k = 0; k < 32; k++) {
        HDErrorInfo e = s->get_error();
        if (e.errorCode == HD_SUCCESS)
            break;
        if (is_force_error(e.errorCode)) {
            uint64_t n = s->n_warnings;
            s->warn_code[n % WG_WARNINGS] = e.errorCode;
            s->warn_time[n % WG_WARNINGS] = t;
            __atomic_store_n(&s->n_warnings, n + 1, __ATOMIC_RELEASE);
            if (e.errorCode == HD_WARM_MOTORS)
                *warm = 1;
            if (worst < 1)
                worst = 1;
        } else if (worst < 2) {
            worst = 2;
            *fatal = e.errorCode; /* the most recent fatal one */
            *internal = e.internalErrorCode;
        }
    }
    return worst;
}

static void read_command(wg_servo *s)
{
    for (int tries = 0; tries < 4; tries++) {
        uint32_t a = __atomic_load_n(&s->cmd_seq, __ATOMIC_ACQUIRE);
        if (a & 1u)
            continue;
        double f0 = s->cmd_force[0], f1 = s->cmd_force[1], f2 = s->cmd_force[2];
        __atomic_thread_fence(__ATOMIC_ACQUIRE);
        if (__atomic_load_n(&s->cmd_seq, __ATOMIC_RELAXED) == a) {
            s->last_cmd[0] = f0;
            s->last_cmd[1] = f1;
            s->last_cmd[2] = f2;
            return;
        }
    }
}

static void publish(wg_servo *s, const double pos[3], int buttons, double t)
{
    uint32_t q = s->smp_seq;
    __atomic_store_n(&s->smp_seq, q + 1, __ATOMIC_RELAXED);
    __atomic_thread_fence(__ATOMIC_RELEASE);
    s->tick = s->tick + 1;
    s->pos_mm[0] = pos[0];
    s->pos_mm[1] = pos[1];
    s->pos_mm[2] = pos[2];
    s->buttons = buttons;
    s->t_host = t;
    __atomic_store_n(&s->smp_seq, q + 2, __ATOMIC_RELEASE);
}

static void fatal_end(wg_servo *s, uint32_t code, int32_t internal)
{
    s->fatal_internal = internal;
    __atomic_store_n(&s->fatal_code, code, __ATOMIC_RELEASE);
    __atomic_store_n(&s->done, 1, __ATOMIC_RELEASE);
}

static void record_timing(wg_servo *s, double t0)
{
    uint64_t n = s->n_timing;
    s->tick_start[n % WG_TIMING] = t0;
    s->tick_duration[n % WG_TIMING] = (float)(now_s() - t0);
    __atomic_store_n(&s->n_timing, n + 1, __ATOMIC_RELEASE);
}

unsigned int wg_servo_callback(void *user)
{
    wg_servo *s = (wg_servo *)user;
    double t0 = now_s();
    double pos[3] = {0.0, 0.0, 0.0}, force[3] = {0.0, 0.0, 0.0};
    int buttons = 0, warm = 0;
    uint32_t fatal = 0;
    int32_t internal = 0;

    if (s->final_zero_frame) {
        /* the previous frame's force went out before its error was found: zero it now */
        s->begin_frame(s->handle);
        s->set_doublev(HD_CURRENT_FORCE, force);
        s->end_frame(s->handle);
        drain_errors(s, t0, &fatal, &internal, &warm);
        __atomic_store_n(&s->done, 1, __ATOMIC_RELEASE);
        record_timing(s, t0);
        return HD_CALLBACK_DONE;
    }

    s->begin_frame(s->handle);
    s->get_doublev(HD_CURRENT_POSITION, pos);
    s->get_integerv(HD_CURRENT_BUTTONS, &buttons);
    int found = drain_errors(s, t0, &fatal, &internal, &warm);
    if (found == 2) {
        s->set_doublev(HD_CURRENT_FORCE, force); /* zero */
        s->end_frame(s->handle);
        fatal_end(s, fatal, internal);
        record_timing(s, t0);
        return HD_CALLBACK_DONE;
    }

    read_command(s);
    if (found == 1) {
        s->gain = 0.0;
        s->quiet = 0;
        if (warm)
            s->warm = 1;
    } else if (s->stop) {
        s->gain = s->gain > s->ramp_step ? s->gain - s->ramp_step : 0.0;
    } else {
        uint32_t need = s->warm ? s->warm_clear_ticks : s->clear_ticks;
        if (s->quiet < need) {
            s->quiet++;
        } else {
            s->warm = 0;
            s->gain = s->gain + s->ramp_step < 1.0 ? s->gain + s->ramp_step : 1.0;
        }
    }
    if (found == 0) {
        double g = s->gain;
        force[0] = g * s->last_cmd[0];
        force[1] = g * s->last_cmd[1];
        force[2] = g * s->last_cmd[2];
        double n2 = force[0] * force[0] + force[1] * force[1] + force[2] * force[2];
        double lim = s->force_limit;
        if (!(n2 <= lim * lim)) { /* also NaN */
            double k = (n2 > 0.0 && isfinite(n2)) ? lim / sqrt(n2) : 0.0;
            force[0] *= k;
            force[1] *= k;
            force[2] *= k;
            s->clamped = s->clamped + 1;
        }
    }
    s->set_doublev(HD_CURRENT_FORCE, force);
    s->end_frame(s->handle);

    found = drain_errors(s, t0, &fatal, &internal, &warm);
    if (found == 2) {
        s->fatal_internal = internal;
        __atomic_store_n(&s->fatal_code, fatal, __ATOMIC_RELEASE);
        s->final_zero_frame = 1;
    } else if (found == 1) {
        s->gain = 0.0; /* from the next tick: the error came after this tick's force */
        s->quiet = 0;
        if (warm)
            s->warm = 1;
    }
    if (s->stop && s->gain == 0.0)
        __atomic_store_n(&s->ramped_out, 1, __ATOMIC_RELEASE);
    publish(s, pos, buttons, t0);
    record_timing(s, t0);
    return HD_CALLBACK_CONTINUE;
}

/* The bare minimum a servo callback does (read, write the command, check errors), for the
   benchmark's baseline: no policy, no exchange. */
unsigned int wg_bare_callback(void *user)
{
    wg_servo *s = (wg_servo *)user;
    double t0 = now_s();
    double pos[3], force[3] = {0.0, 0.0, 0.0};
    int buttons;
    s->begin_frame(s->handle);
    s->get_doublev(HD_CURRENT_POSITION, pos);
    s->get_integerv(HD_CURRENT_BUTTONS, &buttons);
    s->set_doublev(HD_CURRENT_FORCE, force);
    s->end_frame(s->handle);
    while (s->get_error().errorCode != HD_SUCCESS) {
    }
    publish(s, pos, buttons, t0);
    record_timing(s, t0);
    return s->stop ? HD_CALLBACK_DONE : HD_CALLBACK_CONTINUE;
}

/* The size of the state, so Python can check its mirror of the layout. */
unsigned long wg_servo_size(void)
{
    return (unsigned long)sizeof(wg_servo);
}
