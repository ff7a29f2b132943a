/* autarep_hw.joint_loops: the per-joint float loops of a control period, compiled.
 *
 * Each function walks the n joints once over float64 arrays of shape (n,) (the documentation of
 * each is in joint_loops.pyi, beside its Python signature). At n = 5 a NumPy call costs about as
 * much as the arithmetic of all five joints here, and a Python loop over floats ten times that:
 * these loops were the largest part of the simulated arm's step and of the supervisor's checks.
 *
 * The arithmetic is written in the order the Python it replaced used, and built with
 * -ffp-contract=off (no fused multiply-add), so every result is the same double, bit for bit.
 * max(a, b) and min(a, b) are Python's: the first argument unless the second is strictly
 * greater (smaller), which keeps the sign of a zero the way the Python loops did.
 *
 * Each function declares its arguments in a table (name and kind) that `unpack` checks and
 * resolves, so a wrong dtype, length or count is a TypeError or ValueError naming the argument.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdbool.h>
#include <string.h>

/* the simulated arm's Coulomb friction and gear loss are smoothed over this speed [rad/s]
 * (the module's FRICTION_SMOOTHING_RAD_S; autarep_hw.sim_backend.plant) */
#define FRICTION_SMOOTHING_RAD_S 0.02
/* the most arguments a function takes */
#define MAX_ARGS 8
/* a strided (non-contiguous) input of up to this many values is copied before the loop;
 * outputs must be contiguous */
#define STRIDED_MAX 64
#define COUNT(table) ((Py_ssize_t)(sizeof(table) / sizeof((table)[0])))

static double py_max(double a, double b) { return b > a ? b : a; }
static double py_min(double a, double b) { return b < a ? b : a; }

/* An argument: its name and kind — IN an array of n values, JOINTS one of n rows of 6, OUT an
 * array of n values written (writable, C-contiguous), NUMBER a float. */
typedef enum { IN, JOINTS, OUT, NUMBER } Kind;
typedef struct {
    const char *name;
    Kind kind;
} Arg;

/* One call's arguments resolved: arrays and numbers by position, n the joints (the length of
 * the first array), the buffers held and room to copy strided inputs into. */
typedef struct {
    double *array[MAX_ARGS];
    double number[MAX_ARGS];
    Py_ssize_t n;
    Py_buffer views[MAX_ARGS];
    double copies[MAX_ARGS][STRIDED_MAX];
    int held;
} Call;

static void release(Call *call) {
    for (int i = 0; i < call->held; i++) {
        PyBuffer_Release(&call->views[i]);
    }
    call->held = 0;
}

/* The float64 array `object` for argument `arg` (a strided input is copied, as a backend may
 * hand out views); NULL with an error naming it otherwise. */
static double *resolve_array(Call *call, PyObject *object, const Arg *arg) {
    Py_buffer *view = &call->views[call->held];
    int flags = arg->kind == OUT ? PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE
                                 : PyBUF_RECORDS_RO;
    if (PyObject_GetBuffer(object, view, flags) < 0) {
        return NULL;
    }
    double *copy = call->copies[call->held];
    call->held++;
    if (view->format == NULL || strcmp(view->format, "d") != 0 || view->itemsize != 8) {
        PyErr_Format(PyExc_TypeError, "%s: expected a float64 array", arg->name);
        return NULL;
    }
    Py_ssize_t count = view->len / 8;
    Py_ssize_t per_joint = arg->kind == JOINTS ? 6 : 1;
    if (call->n < 0) {
        call->n = count / per_joint;
    }
    if (count != call->n * per_joint) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd values, got %zd", arg->name,
                     call->n * per_joint, count);
        return NULL;
    }
    if (PyBuffer_IsContiguous(view, 'C')) {
        return (double *)view->buf;
    }
    if (view->ndim != 1 || count > STRIDED_MAX) {
        PyErr_Format(PyExc_ValueError, "%s: expected a contiguous array", arg->name);
        return NULL;
    }
    for (Py_ssize_t i = 0; i < count; i++) {
        memcpy(&copy[i], (const char *)view->buf + i * view->strides[0], sizeof(double));
    }
    return copy;
}

/* Check and resolve the arguments of `function` against its table; false with an error set
 * (and nothing held) otherwise. */
static bool unpack(Call *call, const char *function, const Arg *table, Py_ssize_t count,
                   PyObject *const *args, Py_ssize_t nargs) {
    call->held = 0;
    call->n = -1;
    if (nargs != count) {
        PyErr_Format(PyExc_TypeError, "%s() takes %zd arguments (%zd given)", function, count,
                     nargs);
        return false;
    }
    for (Py_ssize_t i = 0; i < count; i++) {
        if (table[i].kind == NUMBER) {
            call->number[i] = PyFloat_AsDouble(args[i]);
            if (call->number[i] == -1.0 && PyErr_Occurred()) {
                release(call);
                return false;
            }
        } else if ((call->array[i] = resolve_array(call, args[i], &table[i])) == NULL) {
            release(call);
            return false;
        }
    }
    return true;
}

/* The DC-servo envelope of one joint at speed w. */
static void envelope(double w, double limit, double no_load, double *low, double *high) {
    double share = py_max(1.0 - fabs(w) / no_load, 0.0);
    *low = w < 0 ? -limit * share : -limit;
    *high = w > 0 ? limit * share : limit;
}

static const Arg DRIVE_ENVELOPE[] = {
    {"v", IN}, {"limit", IN}, {"no_load", IN}, {"low", OUT}, {"high", OUT}};

static PyObject *drive_envelope(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    Call c;
    if (!unpack(&c, "drive_envelope", DRIVE_ENVELOPE, COUNT(DRIVE_ENVELOPE), args, nargs)) {
        return NULL;
    }
    const double *v = c.array[0], *limit = c.array[1], *no_load = c.array[2];
    for (Py_ssize_t i = 0; i < c.n; i++) {
        envelope(v[i], limit[i], no_load[i], &c.array[3][i], &c.array[4][i]);
    }
    release(&c);
    Py_RETURN_NONE;
}

static const Arg DRIVE_CLAMP[] = {
    {"tau", IN}, {"v", IN}, {"limit", IN}, {"no_load", IN}, {"out", OUT}};

static PyObject *drive_clamp(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    Call c;
    if (!unpack(&c, "drive_clamp", DRIVE_CLAMP, COUNT(DRIVE_CLAMP), args, nargs)) {
        return NULL;
    }
    const double *tau = c.array[0], *v = c.array[1], *limit = c.array[2], *no_load = c.array[3];
    for (Py_ssize_t i = 0; i < c.n; i++) {
        double low, high;
        envelope(v[i], limit[i], no_load[i], &low, &high);
        c.array[4][i] = py_min(py_max(tau[i], low), high);
    }
    release(&c);
    Py_RETURN_NONE;
}

static const Arg GEAR_OUTPUT[] = {{"tau", IN}, {"v", IN}, {"loss", IN}, {"out", OUT}};

static PyObject *gear_output(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    Call c;
    if (!unpack(&c, "gear_output", GEAR_OUTPUT, COUNT(GEAR_OUTPUT), args, nargs)) {
        return NULL;
    }
    const double *tau = c.array[0], *v = c.array[1], *loss = c.array[2];
    for (Py_ssize_t i = 0; i < c.n; i++) {
        c.array[3][i] = tau[i] - loss[i] * fabs(tau[i]) * tanh(v[i] / FRICTION_SMOOTHING_RAD_S);
    }
    release(&c);
    Py_RETURN_NONE;
}

static const Arg JOINT_TORQUE[] = {
    {"q", IN}, {"v", IN}, {"tau_in", IN}, {"joints", JOINTS}, {"out", OUT}};

static PyObject *joint_torque(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    Call c;
    if (!unpack(&c, "joint_torque", JOINT_TORQUE, COUNT(JOINT_TORQUE), args, nargs)) {
        return NULL;
    }
    const double *q = c.array[0], *v = c.array[1], *tau_in = c.array[2], *joints = c.array[3];
    for (Py_ssize_t i = 0; i < c.n; i++) {
        /* Coulomb [N·m], viscous [N·m·s/rad], the stops [rad], stiffness, damping */
        const double *row = joints + 6 * i;
        double coulomb = row[0], viscous = row[1], lower = row[2], upper = row[3];
        double k = row[4], d = row[5];
        double qi = q[i], vi = v[i];
        double tau = tau_in[i];
        tau -= coulomb * tanh(vi / FRICTION_SMOOTHING_RAD_S) + viscous * vi;
        /* a one-sided spring-damper: it pushes the joint back into its range, never pulls it
         * towards the stop (so a joint leaving the stop fast feels nothing) */
        if (qi < lower) {
            tau += py_max(k * (lower - qi) - d * vi, 0.0);
        } else if (qi > upper) {
            tau -= py_max(k * (qi - upper) + d * vi, 0.0);
        }
        c.array[4][i] = tau;
    }
    release(&c);
    Py_RETURN_NONE;
}

static const Arg ADVANCE[] = {{"q", IN},      {"v", IN},     {"dq", IN},   {"dv", IN},
                              {"h", NUMBER}, {"q_out", OUT}, {"v_out", OUT}};

static PyObject *advance(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    Call c;
    if (!unpack(&c, "advance", ADVANCE, COUNT(ADVANCE), args, nargs)) {
        return NULL;
    }
    const double *q = c.array[0], *v = c.array[1], *dq = c.array[2], *dv = c.array[3];
    double h = c.number[4];
    for (Py_ssize_t i = 0; i < c.n; i++) {
        double q_next = q[i] + h * dq[i], v_next = v[i] + h * dv[i];
        c.array[5][i] = q_next;
        c.array[6][i] = v_next;
    }
    release(&c);
    Py_RETURN_NONE;
}

static const Arg ENCODER_READING[] = {
    {"shaft", IN},          {"direction", IN},     {"offset", IN}, {"noise", IN},
    {"counts_per_rad", IN}, {"rad_per_count", IN}, {"out", OUT}};

static PyObject *encoder_reading(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    Call c;
    if (!unpack(&c, "encoder_reading", ENCODER_READING, COUNT(ENCODER_READING), args, nargs)) {
        return NULL;
    }
    const double *shaft = c.array[0], *direction = c.array[1], *offset = c.array[2];
    const double *noise = c.array[3], *counts = c.array[4], *step = c.array[5];
    for (Py_ssize_t i = 0; i < c.n; i++) {
        double raw = direction[i] * shaft[i] + offset[i] + noise[i];
        c.array[6][i] = counts[i] > 0 ? floor(raw * counts[i]) * step[i] : raw;
    }
    release(&c);
    Py_RETURN_NONE;
}

static const Arg FILTERED_VELOCITY[] = {{"q", IN},          {"q_prev", OUT},     {"v", IN},
                                        {"alpha", NUMBER}, {"inv_dt", NUMBER}, {"out", OUT}};

static PyObject *filtered_velocity(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    Call c;
    if (!unpack(&c, "filtered_velocity", FILTERED_VELOCITY, COUNT(FILTERED_VELOCITY), args,
                nargs)) {
        return NULL;
    }
    const double *q = c.array[0], *v = c.array[2];
    double *q_prev = c.array[1];
    double alpha = c.number[3], inv_dt = c.number[4];
    for (Py_ssize_t i = 0; i < c.n; i++) {
        c.array[5][i] = v[i] + alpha * ((q[i] - q_prev[i]) * inv_dt - v[i]);
        q_prev[i] = q[i];
    }
    release(&c);
    Py_RETURN_NONE;
}

static const Arg STATE_WITHIN_LIMITS[] = {
    {"q", IN},     {"qd", IN},    {"q_prev", IN}, {"dt", NUMBER}, {"interval", NUMBER},
    {"lower", IN}, {"upper", IN}, {"velocity_limit", IN}};

static PyObject *state_within_limits(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    Call c;
    if (!unpack(&c, "state_within_limits", STATE_WITHIN_LIMITS, COUNT(STATE_WITHIN_LIMITS),
                args, nargs)) {
        return NULL;
    }
    const double *q = c.array[0], *qd = c.array[1], *q_prev = c.array[2];
    const double *lower = c.array[5], *upper = c.array[6], *v_max = c.array[7];
    double dt = c.number[3], interval = c.number[4];
    bool within = true;
    for (Py_ssize_t i = 0; i < c.n && within; i++) {
        double x = q[i], v = qd[i], ahead = x + v * dt;
        /* every comparison with a NaN is false: a NaN anywhere fails */
        within = lower[i] <= x && x <= upper[i] && lower[i] <= ahead && ahead <= upper[i]
                 && fabs(v) <= v_max[i] && fabs(x - q_prev[i]) <= v_max[i] * interval;
    }
    release(&c);
    return PyBool_FromLong(within);
}

static const Arg ALL_WITHIN[] = {{"value", IN}, {"bound", IN}};

static PyObject *all_within(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    Call c;
    if (!unpack(&c, "all_within", ALL_WITHIN, COUNT(ALL_WITHIN), args, nargs)) {
        return NULL;
    }
    bool within = true;
    for (Py_ssize_t i = 0; i < c.n && within; i++) {
        within = fabs(c.array[0][i]) <= c.array[1][i];
    }
    release(&c);
    return PyBool_FromLong(within);
}

static const Arg ALL_FINITE[] = {{"value", IN}};

static PyObject *all_finite(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    Call c;
    if (!unpack(&c, "all_finite", ALL_FINITE, COUNT(ALL_FINITE), args, nargs)) {
        return NULL;
    }
    bool finite = true;
    for (Py_ssize_t i = 0; i < c.n && finite; i++) {
        finite = isfinite(c.array[0][i]);
    }
    release(&c);
    return PyBool_FromLong(finite);
}

static const Arg LIMIT_COMMAND[] = {{"tau", IN},  {"previous", IN},     {"limit", IN},
                                    {"rate", IN}, {"interval", NUMBER}, {"out", OUT}};

static PyObject *limit_command(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    Call c;
    if (!unpack(&c, "limit_command", LIMIT_COMMAND, COUNT(LIMIT_COMMAND), args, nargs)) {
        return NULL;
    }
    const double *tau = c.array[0], *previous = c.array[1], *limit = c.array[2];
    const double *rate = c.array[3];
    double interval = c.number[4];
    long limited = 0;
    for (Py_ssize_t i = 0; i < c.n; i++) {
        if (!isfinite(tau[i])) {
            limited = -1;
            break;
        }
        double step = rate[i] * interval;
        double low = py_max(-limit[i], previous[i] - step);
        double high = py_min(limit[i], previous[i] + step);
        double x = tau[i];
        double y = x < low ? low : x > high ? high : x;
        c.array[5][i] = y;
        limited += y != x;
    }
    release(&c);
    return PyLong_FromLong(limited);
}

#define METHOD(name) {#name, (PyCFunction)(void (*)(void))name, METH_FASTCALL, NULL}

static PyMethodDef methods[] = {
    METHOD(drive_envelope),  METHOD(drive_clamp),         METHOD(gear_output),
    METHOD(joint_torque),    METHOD(advance),             METHOD(encoder_reading),
    METHOD(filtered_velocity), METHOD(state_within_limits), METHOD(all_within),
    METHOD(all_finite),      METHOD(limit_command),       {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "joint_loops",
    "The per-joint float loops of a control period, compiled (see joint_loops.pyi).", -1,
    methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit_joint_loops(void) {
    PyObject *m = PyModule_Create(&module);
    if (m == NULL) {
        return NULL;
    }
    PyObject *smoothing = PyFloat_FromDouble(FRICTION_SMOOTHING_RAD_S);
    if (PyModule_AddObjectRef(m, "FRICTION_SMOOTHING_RAD_S", smoothing) < 0) {
        Py_XDECREF(smoothing);
        Py_DECREF(m);
        return NULL;
    }
    Py_DECREF(smoothing);
    return m;
}
