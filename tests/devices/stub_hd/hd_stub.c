/*
 * A stand-in for the OpenHaptics HD library (libHD.so), for the tests of
 * wiggle/devices/openhaptics.py.  Not 3D Systems code: written for wiggle from the
 * public HD API declarations (hdDefines.h, hdDevice.h, hdScheduler.h, hdExport.h of
 * OpenHaptics 3.x), with the same exported names, signatures and numeric values.
 *
 * Build:  gcc -shared -fPIC -O2 -o libHD.so hd_stub.c -lpthread
 *
 * What it does
 *   - a real servo thread at ~1 kHz (CLOCK_MONOTONIC, absolute sleeps) that calls the
 *     callbacks scheduled with hdScheduleAsynchronous until they return
 *     HD_CALLBACK_DONE or are unscheduled;
 *   - a scripted device: position = base + (amp * sin(2 pi f t), 0, 0) in mm, with t the
 *     servo time (ticks / 1000 s); buttons; nominal forces; usable workspace;
 *   - records every force set with hdSetDoublev(HD_CURRENT_FORCE): the last one, how many,
 *     the largest norm, how many while force output was disabled, and the force in effect
 *     when hdUnschedule was called;
 *   - an error stack (hdGetError pops the most recent first), with injected errors;
 *   - a log of the lifecycle calls (init, enable, schedule, start/stop, unschedule,
 *     disable) in order;
 *   - protocol checks, each failure counted in a violation counter with the last message:
 *     handles passed back equal the ones handed out, frames nest and are only opened on
 *     the servo thread, at most one frame per servo tick (HD_ONE_FRAME_LIMIT, on by default
 *     in the real library), state reads and force writes only inside a frame, known
 *     parameter codes only, no calls on a device that is not initialised, no disable while
 *     the scheduler runs, no callback returning with its frame still open.
 *
 * Test control: the stub_* functions at the end.
 */
#define _GNU_SOURCE
#include <limits.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>
#include <time.h>

#define EXPORT __attribute__((visibility("default")))

/* ---- types and values from hdDefines.h / hdScheduler.h (OpenHaptics 3.x) ---------- */
typedef unsigned int HDuint;
typedef unsigned char HDboolean;
typedef unsigned long HDulong;
typedef unsigned short HDushort;
typedef int HDint;
typedef double HDdouble;
typedef unsigned int HDerror;
typedef unsigned int HDenum;
typedef const char *HDstring;
typedef unsigned int HHD;
typedef struct {
    HDerror errorCode;
    int internalErrorCode;
    HHD hHD;
} HDErrorInfo;
typedef unsigned int HDCallbackCode;
typedef unsigned long HDSchedulerHandle;
/* HDCALLBACK is __attribute__((stdcall)) on Linux in hdExport.h: ignored on x86_64. */
typedef HDCallbackCode (*HDSchedulerCallback)(void *pUserData);

#define HD_SUCCESS 0x0000
#define HD_INVALID_ENUM 0x0100
#define HD_INVALID_VALUE 0x0101
#define HD_INVALID_OPERATION 0x0102
#define HD_INVALID_INPUT_TYPE 0x0103
#define HD_BAD_HANDLE 0x0104
#define HD_WARM_MOTORS 0x0200
#define HD_EXCEEDED_MAX_FORCE 0x0201
#define HD_EXCEEDED_MAX_FORCE_IMPULSE 0x0202
#define HD_EXCEEDED_MAX_VELOCITY 0x0203
#define HD_FORCE_ERROR 0x0204
#define HD_DEVICE_FAULT 0x0300
#define HD_DEVICE_ALREADY_INITIATED 0x0301
#define HD_COMM_ERROR 0x0302
#define HD_COMM_CONFIG_ERROR 0x0303
#define HD_TIMER_ERROR 0x0304
#define HD_ILLEGAL_BEGIN 0x0400
#define HD_ILLEGAL_END 0x0401
#define HD_FRAME_ERROR 0x0402
#define HD_INVALID_PRIORITY 0x0500
#define HD_SCHEDULER_FULL 0x0501
#define HD_INVALID_LICENSE 0x0600

#define HD_CURRENT_BUTTONS 0x2000
#define HD_CURRENT_POSITION 0x2050
#define HD_DEVICE_MODEL_TYPE 0x2501
#define HD_DEVICE_DRIVER_VERSION 0x2502
#define HD_DEVICE_VENDOR 0x2503
#define HD_DEVICE_SERIAL_NUMBER 0x2504
#define HD_USABLE_WORKSPACE_DIMENSIONS 0x2551
#define HD_UPDATE_RATE 0x2600
#define HD_NOMINAL_MAX_FORCE 0x2603
#define HD_NOMINAL_MAX_CONTINUOUS_FORCE 0x2604
#define HD_CURRENT_FORCE 0x2700
#define HD_FORCE_OUTPUT 0x4000

#define HD_CALLBACK_DONE 0
#define HD_CALLBACK_CONTINUE 1
#define HD_INVALID_HANDLE 0xFFFFFFFF

/* ---- state ---------------------------------------------------------------------- */
#define MAX_CALLBACKS 8
#define MAX_ERRORS 16
#define PI 3.14159265358979323846

typedef struct {
    HDSchedulerHandle id;
    HDSchedulerCallback cb;
    void *user;
    int active;
} Callback;

static pthread_mutex_t mu = PTHREAD_MUTEX_INITIALIZER;
static pthread_cond_t cv = PTHREAD_COND_INITIALIZER;
static __thread int on_servo_thread = 0;

static struct {
    /* device */
    int initialized;
    HHD handle;
    unsigned init_count;
    char init_name[128];
    int force_output;
    double base_mm[3], amp_mm, freq_hz;
    int buttons;
    double max_force, cont_force;
    /* scheduler */
    int running, stop_request;
    pthread_t thread;
    Callback cbs[MAX_CALLBACKS];
    int ncbs;
    HDSchedulerHandle next_id;
    int in_callback;
    HDSchedulerHandle current_id;
    unsigned long ticks;
    int paused;
    unsigned last_priority;
    /* frames */
    int in_frame;
    unsigned frames_this_tick;
    /* forces */
    double last_force[3];
    unsigned long force_count, forces_while_disabled;
    double max_force_norm, force_norm_at_unschedule;
    /* errors */
    HDErrorInfo errors[MAX_ERRORS];
    int nerrors;
    HDerror inject_end, inject_begin, fail_init, fail_scheduler;
    HDerror repeat_code; /* pushed at every hdEndFrame while repeat_ticks > 0 */
    unsigned long repeat_ticks;
    int update_rate; /* what HD_UPDATE_RATE reports (0: 1000) */
    /* the norm of every force written, a ring (tests of ramps) */
    double force_norms[8192];
    unsigned long n_force_norms;
    int inject_internal, fail_init_internal;
    /* checks */
    unsigned long violations;
    char last_violation[256];
    char log[4096];
} S;

static void defaults(void)
{
    memset(&S, 0, sizeof S);
    S.base_mm[0] = 12.0;
    S.base_mm[1] = -34.0;
    S.base_mm[2] = 56.0;
    S.max_force = 3.3;   /* Touch: nominal max force, N */
    S.cont_force = 0.88; /* Touch: nominal max continuous force, N */
    S.next_id = 0x100000007UL; /* > 2^32: a binding that truncates the handle fails */
    S.force_norm_at_unschedule = -1.0;
    S.last_priority = 0;
}

__attribute__((constructor)) static void stub_init(void) { defaults(); }

/* All helpers below run with mu held. */
static void violation(const char *fmt, ...)
{
    va_list ap;
    S.violations++;
    va_start(ap, fmt);
    vsnprintf(S.last_violation, sizeof S.last_violation, fmt, ap);
    va_end(ap);
}

static void push_error(HDerror code, int internal)
{
    if (S.nerrors < MAX_ERRORS) {
        S.errors[S.nerrors].errorCode = code;
        S.errors[S.nerrors].internalErrorCode = internal;
        S.errors[S.nerrors].hHD = S.initialized ? S.handle : HD_INVALID_HANDLE;
        S.nerrors++;
    }
}

static void log_call(const char *name)
{
    size_t n = strlen(S.log);
    snprintf(S.log + n, sizeof S.log - n, "%s%s", n ? "," : "", name);
}

static int need_device(const char *fn, HHD h, int check_handle)
{
    if (!S.initialized) {
        violation("%s without an initialised device", fn);
        push_error(HD_INVALID_OPERATION, 0);
        return 0;
    }
    if (check_handle && h != S.handle) {
        violation("%s(0x%X): not the handle hdInitDevice returned (0x%X)", fn, h, S.handle);
        push_error(HD_BAD_HANDLE, 0);
        return 0;
    }
    return 1;
}

static void position_now(double out[3])
{
    double t = (double)S.ticks / 1000.0;
    out[0] = S.base_mm[0] + S.amp_mm * sin(2.0 * PI * S.freq_hz * t);
    out[1] = S.base_mm[1];
    out[2] = S.base_mm[2];
}

/* ---- hdDevice.h ------------------------------------------------------------------- */
EXPORT HHD hdInitDevice(HDstring pConfigName)
{
    HHD h = HD_INVALID_HANDLE;
    pthread_mutex_lock(&mu);
    log_call("hdInitDevice");
    snprintf(S.init_name, sizeof S.init_name, "%s", pConfigName ? pConfigName : "(default)");
    if (S.fail_init) {
        push_error(S.fail_init, S.fail_init_internal);
    } else if (S.initialized) {
        push_error(HD_DEVICE_ALREADY_INITIATED, 0);
    } else {
        S.init_count++;
        S.initialized = 1;
        S.force_output = 0;
        S.handle = 0x80000000u + S.init_count; /* not 0: a binding passing 0 fails */
        h = S.handle;
    }
    pthread_mutex_unlock(&mu);
    return h;
}

EXPORT void hdMakeCurrentDevice(HHD hHD)
{
    pthread_mutex_lock(&mu);
    need_device("hdMakeCurrentDevice", hHD, 1);
    pthread_mutex_unlock(&mu);
}

EXPORT void hdDisableDevice(HHD hHD)
{
    pthread_mutex_lock(&mu);
    log_call("hdDisableDevice");
    if (need_device("hdDisableDevice", hHD, 1)) {
        if (S.running)
            violation("hdDisableDevice while the scheduler runs (call hdStopScheduler first)");
        S.initialized = 0;
        S.force_output = 0;
    }
    pthread_mutex_unlock(&mu);
}

EXPORT HHD hdGetCurrentDevice(void)
{
    HHD h;
    pthread_mutex_lock(&mu);
    h = S.initialized ? S.handle : HD_INVALID_HANDLE;
    pthread_mutex_unlock(&mu);
    return h;
}

EXPORT void hdBeginFrame(HHD hHD)
{
    pthread_mutex_lock(&mu);
    if (need_device("hdBeginFrame", hHD, 1)) {
        if (!on_servo_thread)
            violation("hdBeginFrame outside the servo thread");
        if (S.in_frame)
            violation("hdBeginFrame inside a frame (frames do not nest)");
        S.frames_this_tick++;
        if (S.frames_this_tick > 1) {
            violation("second frame in one servo tick (HD_ONE_FRAME_LIMIT)");
            push_error(HD_ILLEGAL_BEGIN, 0);
        }
        S.in_frame = 1;
        if (S.inject_begin) {
            push_error(S.inject_begin, S.inject_internal);
            S.inject_begin = 0;
        }
    }
    pthread_mutex_unlock(&mu);
}

EXPORT void hdEndFrame(HHD hHD)
{
    pthread_mutex_lock(&mu);
    if (need_device("hdEndFrame", hHD, 1)) {
        if (!S.in_frame) {
            violation("hdEndFrame without hdBeginFrame");
            push_error(HD_ILLEGAL_END, 0);
        }
        S.in_frame = 0;
        if (S.repeat_ticks > 0) {
            push_error(S.repeat_code, 0);
            S.repeat_ticks--;
        }
        if (S.inject_end) {
            push_error(S.inject_end, S.inject_internal);
            S.inject_end = 0;
        }
    }
    pthread_mutex_unlock(&mu);
}

EXPORT HDErrorInfo hdGetError(void)
{
    HDErrorInfo e;
    pthread_mutex_lock(&mu);
    if (S.nerrors > 0) {
        e = S.errors[--S.nerrors]; /* most recent first */
    } else {
        e.errorCode = HD_SUCCESS;
        e.internalErrorCode = 0;
        e.hHD = S.initialized ? S.handle : HD_INVALID_HANDLE;
    }
    pthread_mutex_unlock(&mu);
    return e;
}

EXPORT HDstring hdGetErrorString(HDerror errorCode)
{
    switch (errorCode) {
    case HD_SUCCESS: return "No error";
    case HD_INVALID_ENUM: return "Invalid enumeration (stub)";
    case HD_INVALID_OPERATION: return "Invalid operation (stub)";
    case HD_BAD_HANDLE: return "Bad device handle (stub)";
    case HD_EXCEEDED_MAX_FORCE: return "Exceeded max force (stub)";
    case HD_EXCEEDED_MAX_VELOCITY: return "Exceeded max velocity (stub)";
    case HD_DEVICE_FAULT: return "Device fault (stub)";
    case HD_DEVICE_ALREADY_INITIATED: return "Device already initiated (stub)";
    case HD_COMM_ERROR: return "Communication error (stub)";
    case HD_TIMER_ERROR: return "Timer error (stub)";
    case HD_ILLEGAL_BEGIN: return "Illegal begin frame (stub)";
    case HD_ILLEGAL_END: return "Illegal end frame (stub)";
    default: return "Unknown error (stub)";
    }
}

EXPORT void hdEnable(HDenum cap)
{
    pthread_mutex_lock(&mu);
    log_call(cap == HD_FORCE_OUTPUT ? "hdEnable(HD_FORCE_OUTPUT)" : "hdEnable(?)");
    if (need_device("hdEnable", 0, 0)) {
        if (cap == HD_FORCE_OUTPUT)
            S.force_output = 1;
        else {
            violation("hdEnable(0x%X): unexpected capability", cap);
            push_error(HD_INVALID_ENUM, 0);
        }
    }
    pthread_mutex_unlock(&mu);
}

EXPORT void hdDisable(HDenum cap)
{
    pthread_mutex_lock(&mu);
    log_call("hdDisable");
    if (need_device("hdDisable", 0, 0) && cap == HD_FORCE_OUTPUT)
        S.force_output = 0;
    pthread_mutex_unlock(&mu);
}

EXPORT HDboolean hdIsEnabled(HDenum cap)
{
    HDboolean b;
    pthread_mutex_lock(&mu);
    b = (HDboolean)(cap == HD_FORCE_OUTPUT && S.force_output);
    pthread_mutex_unlock(&mu);
    return b;
}

EXPORT void hdGetDoublev(HDenum pname, HDdouble *params)
{
    pthread_mutex_lock(&mu);
    if (!params) {
        violation("hdGetDoublev(0x%X, NULL)", pname);
    } else if (need_device("hdGetDoublev", 0, 0)) {
        switch (pname) {
        case HD_CURRENT_POSITION:
            if (!S.in_frame)
                violation("hdGetDoublev(HD_CURRENT_POSITION) outside a frame");
            position_now(params);
            break;
        case HD_NOMINAL_MAX_FORCE: params[0] = S.max_force; break;
        case HD_NOMINAL_MAX_CONTINUOUS_FORCE: params[0] = S.cont_force; break;
        case HD_USABLE_WORKSPACE_DIMENSIONS: {
            /* minx, miny, minz, maxx, maxy, maxz in mm: distinct values, to catch a mix-up */
            static const double ws[6] = {-80.0, -60.0, -35.0, 81.0, 62.0, 43.0};
            memcpy(params, ws, sizeof ws);
            break;
        }
        default:
            violation("hdGetDoublev(0x%X): parameter the stub does not know", pname);
            push_error(HD_INVALID_ENUM, 0);
        }
    }
    pthread_mutex_unlock(&mu);
}

EXPORT void hdGetIntegerv(HDenum pname, HDint *params)
{
    pthread_mutex_lock(&mu);
    if (!params) {
        violation("hdGetIntegerv(0x%X, NULL)", pname);
    } else if (need_device("hdGetIntegerv", 0, 0)) {
        if (pname == HD_UPDATE_RATE) {
            params[0] = S.update_rate ? S.update_rate : 1000; /* the servo runs at 1 kHz */
        } else if (pname == HD_CURRENT_BUTTONS) {
            if (!S.in_frame)
                violation("hdGetIntegerv(HD_CURRENT_BUTTONS) outside a frame");
            params[0] = S.buttons;
        } else {
            violation("hdGetIntegerv(0x%X): parameter the stub does not know", pname);
            push_error(HD_INVALID_ENUM, 0);
        }
    }
    pthread_mutex_unlock(&mu);
}

EXPORT HDstring hdGetString(HDenum pname)
{
    HDstring s = "";
    pthread_mutex_lock(&mu);
    if (need_device("hdGetString", 0, 0)) {
        switch (pname) {
        case HD_DEVICE_MODEL_TYPE: s = "Touch (wiggle stub)"; break;
        case HD_DEVICE_SERIAL_NUMBER: s = "STUB-00042"; break;
        case HD_DEVICE_VENDOR: s = "wiggle tests"; break;
        case HD_DEVICE_DRIVER_VERSION: s = "0.0-stub"; break;
        default:
            violation("hdGetString(0x%X): parameter the stub does not know", pname);
            push_error(HD_INVALID_ENUM, 0);
        }
    }
    pthread_mutex_unlock(&mu);
    return s;
}

EXPORT void hdSetDoublev(HDenum pname, const HDdouble *params)
{
    pthread_mutex_lock(&mu);
    if (!params) {
        violation("hdSetDoublev(0x%X, NULL)", pname);
    } else if (need_device("hdSetDoublev", 0, 0)) {
        if (pname == HD_CURRENT_FORCE) {
            double n = sqrt(params[0] * params[0] + params[1] * params[1] + params[2] * params[2]);
            if (!S.in_frame)
                violation("hdSetDoublev(HD_CURRENT_FORCE) outside a frame");
            if (!on_servo_thread)
                violation("hdSetDoublev(HD_CURRENT_FORCE) outside the servo thread");
            memcpy(S.last_force, params, 3 * sizeof(double));
            S.force_count++;
            if (!S.force_output)
                S.forces_while_disabled++;
            if (!(n <= S.max_force_norm)) /* also records NaN */
                S.max_force_norm = n;
            S.force_norms[S.n_force_norms % 8192] = n;
            S.n_force_norms++;
        } else {
            violation("hdSetDoublev(0x%X): parameter the stub does not know", pname);
            push_error(HD_INVALID_ENUM, 0);
        }
    }
    pthread_mutex_unlock(&mu);
}

/* ---- hdScheduler.h ------------------------------------------------------------------ */
static void sleep_until(struct timespec *next)
{
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, next, NULL) != 0) {
    }
}

static void *servo_main(void *arg)
{
    struct timespec next, now;
    (void)arg;
    on_servo_thread = 1;
    clock_gettime(CLOCK_MONOTONIC, &next);
    pthread_mutex_lock(&mu);
    while (!S.stop_request) {
        if (!S.paused) {
            S.ticks++;
            S.frames_this_tick = 0;
            for (int i = 0; i < S.ncbs; i++) {
                Callback *c = &S.cbs[i];
                HDCallbackCode code;
                if (!c->active)
                    continue;
                S.in_callback = 1;
                S.current_id = c->id;
                pthread_mutex_unlock(&mu); /* the callback calls back into the API */
                code = c->cb(c->user);
                pthread_mutex_lock(&mu);
                S.in_callback = 0;
                if (code != HD_CALLBACK_CONTINUE)
                    c->active = 0;
                if (S.in_frame) {
                    violation("callback returned with its frame still open");
                    S.in_frame = 0;
                }
                pthread_cond_broadcast(&cv);
            }
        }
        pthread_mutex_unlock(&mu);
        next.tv_nsec += 1000000L;
        if (next.tv_nsec >= 1000000000L) {
            next.tv_nsec -= 1000000000L;
            next.tv_sec++;
        }
        clock_gettime(CLOCK_MONOTONIC, &now);
        /* far behind (a loaded machine): resynchronise rather than burst */
        if ((now.tv_sec - next.tv_sec) * 1000000000L + (now.tv_nsec - next.tv_nsec) > 50000000L)
            next = now;
        sleep_until(&next);
        pthread_mutex_lock(&mu);
    }
    pthread_mutex_unlock(&mu);
    return NULL;
}

EXPORT void hdStartScheduler(void)
{
    pthread_mutex_lock(&mu);
    log_call("hdStartScheduler");
    if (S.fail_scheduler) {
        push_error(S.fail_scheduler, 0);
    } else if (!S.running && need_device("hdStartScheduler", 0, 0)) {
        S.stop_request = 0;
        if (pthread_create(&S.thread, NULL, servo_main, NULL) == 0)
            S.running = 1;
        else
            push_error(HD_TIMER_ERROR, 0);
    }
    pthread_mutex_unlock(&mu);
}

EXPORT void hdStopScheduler(void)
{
    pthread_t t;
    int join = 0;
    pthread_mutex_lock(&mu);
    log_call("hdStopScheduler");
    if (on_servo_thread) {
        violation("hdStopScheduler from a scheduler callback");
    } else if (S.running) { /* stopping a stopped scheduler is a no-op */
        S.stop_request = 1;
        t = S.thread;
        join = 1;
    }
    pthread_mutex_unlock(&mu);
    if (join) {
        pthread_join(t, NULL);
        pthread_mutex_lock(&mu);
        S.running = 0;
        pthread_mutex_unlock(&mu);
    }
}

EXPORT void hdSetSchedulerRate(HDulong nRate)
{
    pthread_mutex_lock(&mu);
    if (nRate != 1000)
        violation("hdSetSchedulerRate(%lu): the stub runs at 1000 Hz", nRate);
    pthread_mutex_unlock(&mu);
}

EXPORT HDSchedulerHandle hdScheduleAsynchronous(HDSchedulerCallback pCallback, void *pUserData,
                                                HDushort nPriority)
{
    HDSchedulerHandle id = 0;
    pthread_mutex_lock(&mu);
    log_call("hdScheduleAsynchronous");
    S.last_priority = nPriority;
    if (!pCallback) {
        violation("hdScheduleAsynchronous(NULL)");
        push_error(HD_INVALID_VALUE, 0);
    } else if (S.ncbs >= MAX_CALLBACKS) {
        push_error(HD_SCHEDULER_FULL, 0);
    } else {
        id = S.next_id++;
        S.cbs[S.ncbs].id = id;
        S.cbs[S.ncbs].cb = pCallback;
        S.cbs[S.ncbs].user = pUserData;
        S.cbs[S.ncbs].active = 1;
        S.ncbs++;
    }
    pthread_mutex_unlock(&mu);
    return id;
}

EXPORT void hdUnschedule(HDSchedulerHandle hHandle)
{
    int found = 0;
    pthread_mutex_lock(&mu);
    log_call("hdUnschedule");
    for (int i = 0; i < S.ncbs; i++) {
        if (S.cbs[i].id != hHandle)
            continue;
        found = 1;
        S.cbs[i].active = 0; /* unscheduling a finished callback is harmless */
    }
    if (!found) {
        violation("hdUnschedule(0x%lX): not a handle hdScheduleAsynchronous returned", hHandle);
        push_error(HD_INVALID_OPERATION, 0);
    }
    /* like the real call: once it returns, the callback is not running */
    while (found && !on_servo_thread && S.in_callback && S.current_id == hHandle)
        pthread_cond_wait(&cv, &mu);
    S.force_norm_at_unschedule =
        sqrt(S.last_force[0] * S.last_force[0] + S.last_force[1] * S.last_force[1] +
             S.last_force[2] * S.last_force[2]);
    pthread_mutex_unlock(&mu);
}

/* ---- test control (not part of the HD API) ------------------------------------------ */
EXPORT int stub_reset(void)
{
    int ok;
    pthread_mutex_lock(&mu);
    ok = !S.running;
    if (ok)
        defaults();
    pthread_mutex_unlock(&mu);
    return ok; /* 0: the scheduler still runs, nothing was reset */
}

#define SETTER(decl, body)                                                                  \
    EXPORT void decl                                                                          \
    {                                                                                         \
        pthread_mutex_lock(&mu);                                                              \
        body;                                                                                 \
        pthread_mutex_unlock(&mu);                                                            \
    }

SETTER(stub_set_position(double x, double y, double z),
       S.base_mm[0] = x; S.base_mm[1] = y; S.base_mm[2] = z)
SETTER(stub_set_sine(double amp_mm, double freq_hz), S.amp_mm = amp_mm; S.freq_hz = freq_hz)
SETTER(stub_set_buttons(int buttons), S.buttons = buttons)
SETTER(stub_set_forces(double max_n, double cont_n), S.max_force = max_n; S.cont_force = cont_n)
SETTER(stub_inject_error(unsigned code, int internal), S.inject_end = code;
       S.inject_internal = internal)
SETTER(stub_inject_error_at_begin(unsigned code, int internal), S.inject_begin = code;
       S.inject_internal = internal)
SETTER(stub_fail_init(unsigned code, int internal), S.fail_init = code;
       S.fail_init_internal = internal)
SETTER(stub_fail_scheduler(unsigned code), S.fail_scheduler = code)
SETTER(stub_repeat_error(unsigned code, unsigned long ticks), S.repeat_code = code;
       S.repeat_ticks = ticks)
SETTER(stub_set_update_rate(int hz), S.update_rate = hz)
SETTER(stub_pause_servo(int paused), S.paused = paused)
SETTER(stub_last_force(double out[3]), memcpy(out, S.last_force, 3 * sizeof(double)))

#define GETTER(type, name, expr)                                                            \
    EXPORT type name(void)                                                                    \
    {                                                                                         \
        type v;                                                                               \
        pthread_mutex_lock(&mu);                                                              \
        v = (expr);                                                                           \
        pthread_mutex_unlock(&mu);                                                            \
        return v;                                                                             \
    }

GETTER(unsigned long, stub_force_count, S.force_count)
GETTER(unsigned long, stub_forces_while_disabled, S.forces_while_disabled)
GETTER(double, stub_max_force_norm, S.max_force_norm)
GETTER(double, stub_force_norm_at_unschedule, S.force_norm_at_unschedule)
GETTER(unsigned long, stub_violations, S.violations)
GETTER(unsigned long, stub_ticks, S.ticks)
GETTER(int, stub_scheduler_running, S.running)
GETTER(int, stub_device_initialized, S.initialized)
GETTER(int, stub_force_output_enabled, S.force_output)
GETTER(unsigned, stub_last_priority, S.last_priority)
GETTER(int, stub_pending_errors, S.nerrors)
GETTER(unsigned long, stub_force_norm_count, S.n_force_norms)

/* The last n force norms written (oldest first), n <= 8192; returns how many. */
EXPORT int stub_force_norms(double *out, int n)
{
    int k = 0;
    pthread_mutex_lock(&mu);
    unsigned long total = S.n_force_norms, first = total > (unsigned long)n ? total - n : 0;
    if (total - first > 8192)
        first = total - 8192;
    for (unsigned long i = first; i < total; i++)
        out[k++] = S.force_norms[i % 8192];
    pthread_mutex_unlock(&mu);
    return k;
}

EXPORT int stub_callbacks_active(void)
{
    int n = 0;
    pthread_mutex_lock(&mu);
    for (int i = 0; i < S.ncbs; i++)
        n += S.cbs[i].active;
    pthread_mutex_unlock(&mu);
    return n;
}

/* The strings are copied into the caller's buffer: the state may change right after. */
EXPORT void stub_last_violation(char *out, int size)
{
    pthread_mutex_lock(&mu);
    snprintf(out, (size_t)size, "%s", S.last_violation);
    pthread_mutex_unlock(&mu);
}

EXPORT void stub_call_log(char *out, int size)
{
    pthread_mutex_lock(&mu);
    snprintf(out, (size_t)size, "%s", S.log);
    pthread_mutex_unlock(&mu);
}

EXPORT void stub_init_name(char *out, int size)
{
    pthread_mutex_lock(&mu);
    snprintf(out, (size_t)size, "%s", S.init_name);
    pthread_mutex_unlock(&mu);
}
