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
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdbool.h>
#include <string.h>

/* the simulated arm's Coulomb friction and gear loss are smoothed over this speed [rad/s]
 * (the module's FRICTION_SMOOTHING_RAD_S; autarep_hw.sim_backend.plant) */
#define FRICTION_SMOOTHING_RAD_S 0.02

static double py_max(double a, double b) { return b > a ? b : a; }
static double py_min(double a, double b) { return b < a ? b : a; }

/* a strided (non-contiguous) input of up to this many values is copied before the loop;
 * outputs must be contiguous */
#define STRIDED_MAX 64

/* The arrays of one call: the buffers held, and room to copy strided inputs into. */
typedef struct {
    Py_buffer views[8];
    double copies[8][STRIDED_MAX];
    int held;
} Buffers;

static void release(Buffers *b) {
    for (int i = 0; i < b->held; i++) {
        PyBuffer_Release(&b->views[i]);
    }
    b->held = 0;
}

/* The float64 array args[index] of `*n` × `per_joint` values (`*n` < 0: any number, and `*n`
 * is set to it): writable and C-contiguous when asked, else any 1-D array (a strided one is
 * copied, as a backend may hand out views). NULL with a TypeError or ValueError naming the
 * argument otherwise. */
static double *array(Buffers *b, PyObject *const *args, Py_ssize_t index, Py_ssize_t *n,
                     Py_ssize_t per_joint, bool writable, const char *name) {
    Py_buffer *view = &b->views[b->held];
    int flags = writable ? PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE : PyBUF_RECORDS_RO;
    if (PyObject_GetBuffer(args[index], view, flags) < 0) {
        return NULL;
    }
    double *copy = b->copies[b->held];
    b->held++;
    if (view->format == NULL || strcmp(view->format, "d") != 0 || view->itemsize != 8) {
        PyErr_Format(PyExc_TypeError, "%s: expected a float64 array", name);
        return NULL;
    }
    Py_ssize_t count = view->len / 8;
    if (*n < 0) {
        *n = count;
    } else if (count != *n * per_joint) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd values, got %zd", name,
                     *n * per_joint, count);
        return NULL;
    }
    if (PyBuffer_IsContiguous(view, 'C')) {
        return (double *)view->buf;
    }
    if (view->ndim != 1 || count > STRIDED_MAX) {
        PyErr_Format(PyExc_ValueError, "%s: expected a contiguous array", name);
        return NULL;
    }
    for (Py_ssize_t i = 0; i < count; i++) {
        memcpy(&copy[i], (const char *)view->buf + i * view->strides[0], sizeof(double));
    }
    return copy;
}

static bool arguments(Py_ssize_t nargs, Py_ssize_t expected, const char *function) {
    if (nargs != expected) {
        PyErr_Format(PyExc_TypeError, "%s() takes %zd arguments (%zd given)", function, expected,
                     nargs);
        return false;
    }
    return true;
}

static bool number(PyObject *object, double *value) {
    *value = PyFloat_AsDouble(object);
    return !(*value == -1.0 && PyErr_Occurred());
}

/* The DC-servo envelope of one joint at speed w (autarep_hw.dh's definition). */
static void envelope(double w, double limit, double no_load, double *low, double *high) {
    double share = py_max(1.0 - fabs(w) / no_load, 0.0);
    *low = w < 0 ? -limit * share : -limit;
    *high = w > 0 ? limit * share : limit;
}

/* drive_envelope(v, limit, no_load, low, high) */
static PyObject *drive_envelope(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    Py_ssize_t n = -1;
    if (!arguments(nargs, 5, "drive_envelope")) {
        return NULL;
    }
    Buffers b = {.held = 0};
    const double *v = array(&b, args, 0, &n, 1, false, "v");
    const double *limit = v ? array(&b, args, 1, &n, 1, false, "limit") : NULL;
    const double *no_load = limit ? array(&b, args, 2, &n, 1, false, "no_load") : NULL;
    double *low = no_load ? array(&b, args, 3, &n, 1, true, "low") : NULL;
    double *high = low ? array(&b, args, 4, &n, 1, true, "high") : NULL;
    if (high == NULL) {
        release(&b);
        return NULL;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        envelope(v[i], limit[i], no_load[i], &low[i], &high[i]);
    }
    release(&b);
    Py_RETURN_NONE;
}

/* drive_clamp(tau, v, limit, no_load, out) */
static PyObject *drive_clamp(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    Py_ssize_t n = -1;
    if (!arguments(nargs, 5, "drive_clamp")) {
        return NULL;
    }
    Buffers b = {.held = 0};
    const double *tau = array(&b, args, 0, &n, 1, false, "tau");
    const double *v = tau ? array(&b, args, 1, &n, 1, false, "v") : NULL;
    const double *limit = v ? array(&b, args, 2, &n, 1, false, "limit") : NULL;
    const double *no_load = limit ? array(&b, args, 3, &n, 1, false, "no_load") : NULL;
    double *out = no_load ? array(&b, args, 4, &n, 1, true, "out") : NULL;
    if (out == NULL) {
        release(&b);
        return NULL;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        double low, high;
        envelope(v[i], limit[i], no_load[i], &low, &high);
        out[i] = py_min(py_max(tau[i], low), high);
    }
    release(&b);
    Py_RETURN_NONE;
}

/* gear_output(tau, v, loss, out) */
static PyObject *gear_output(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    Py_ssize_t n = -1;
    if (!arguments(nargs, 4, "gear_output")) {
        return NULL;
    }
    Buffers b = {.held = 0};
    const double *tau = array(&b, args, 0, &n, 1, false, "tau");
    const double *v = tau ? array(&b, args, 1, &n, 1, false, "v") : NULL;
    const double *loss = v ? array(&b, args, 2, &n, 1, false, "loss") : NULL;
    double *out = loss ? array(&b, args, 3, &n, 1, true, "out") : NULL;
    if (out == NULL) {
        release(&b);
        return NULL;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        out[i] = tau[i] - loss[i] * fabs(tau[i]) * tanh(v[i] / FRICTION_SMOOTHING_RAD_S);
    }
    release(&b);
    Py_RETURN_NONE;
}

/* joint_torque(q, v, tau_in, joints, out); joints: n rows of (Coulomb, viscous, lower, upper,
 * stiffness, damping) */
static PyObject *joint_torque(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    Py_ssize_t n = -1;
    if (!arguments(nargs, 5, "joint_torque")) {
        return NULL;
    }
    Buffers b = {.held = 0};
    const double *q = array(&b, args, 0, &n, 1, false, "q");
    const double *v = q ? array(&b, args, 1, &n, 1, false, "v") : NULL;
    const double *tau_in = v ? array(&b, args, 2, &n, 1, false, "tau_in") : NULL;
    const double *joints = tau_in ? array(&b, args, 3, &n, 6, false, "joints") : NULL;
    double *out = joints ? array(&b, args, 4, &n, 1, true, "out") : NULL;
    if (out == NULL) {
        release(&b);
        return NULL;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        const double *c = joints + 6 * i;
        double coulomb = c[0], viscous = c[1], lower = c[2], upper = c[3], k = c[4], d = c[5];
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
        out[i] = tau;
    }
    release(&b);
    Py_RETURN_NONE;
}

/* advance(q, v, dq, dv, h, q_out, v_out) */
static PyObject *advance(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    Py_ssize_t n = -1;
    double h;
    if (!arguments(nargs, 7, "advance") || !number(args[4], &h)) {
        return NULL;
    }
    Buffers b = {.held = 0};
    const double *q = array(&b, args, 0, &n, 1, false, "q");
    const double *v = q ? array(&b, args, 1, &n, 1, false, "v") : NULL;
    const double *dq = v ? array(&b, args, 2, &n, 1, false, "dq") : NULL;
    const double *dv = dq ? array(&b, args, 3, &n, 1, false, "dv") : NULL;
    double *q_out = dv ? array(&b, args, 5, &n, 1, true, "q_out") : NULL;
    double *v_out = q_out ? array(&b, args, 6, &n, 1, true, "v_out") : NULL;
    if (v_out == NULL) {
        release(&b);
        return NULL;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        double q_next = q[i] + h * dq[i], v_next = v[i] + h * dv[i];
        q_out[i] = q_next;
        v_out[i] = v_next;
    }
    release(&b);
    Py_RETURN_NONE;
}

/* encoder_reading(shaft, direction, offset, noise, counts_per_rad, rad_per_count, out) */
static PyObject *encoder_reading(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    Py_ssize_t n = -1;
    if (!arguments(nargs, 7, "encoder_reading")) {
        return NULL;
    }
    Buffers b = {.held = 0};
    const double *shaft = array(&b, args, 0, &n, 1, false, "shaft");
    const double *direction = shaft ? array(&b, args, 1, &n, 1, false, "direction") : NULL;
    const double *offset = direction ? array(&b, args, 2, &n, 1, false, "offset") : NULL;
    const double *noise = offset ? array(&b, args, 3, &n, 1, false, "noise") : NULL;
    const double *counts = noise ? array(&b, args, 4, &n, 1, false, "counts_per_rad") : NULL;
    const double *step = counts ? array(&b, args, 5, &n, 1, false, "rad_per_count") : NULL;
    double *out = step ? array(&b, args, 6, &n, 1, true, "out") : NULL;
    if (out == NULL) {
        release(&b);
        return NULL;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        double raw = direction[i] * shaft[i] + offset[i] + noise[i];
        out[i] = counts[i] > 0 ? floor(raw * counts[i]) * step[i] : raw;
    }
    release(&b);
    Py_RETURN_NONE;
}

/* filtered_velocity(q, q_prev, v, alpha, inv_dt, out) */
static PyObject *filtered_velocity(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    Py_ssize_t n = -1;
    double alpha, inv_dt;
    if (!arguments(nargs, 6, "filtered_velocity") || !number(args[3], &alpha)
        || !number(args[4], &inv_dt)) {
        return NULL;
    }
    Buffers b = {.held = 0};
    const double *q = array(&b, args, 0, &n, 1, false, "q");
    double *q_prev = q ? array(&b, args, 1, &n, 1, true, "q_prev") : NULL;
    const double *v = q_prev ? array(&b, args, 2, &n, 1, false, "v") : NULL;
    double *out = v ? array(&b, args, 5, &n, 1, true, "out") : NULL;
    if (out == NULL) {
        release(&b);
        return NULL;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        out[i] = v[i] + alpha * ((q[i] - q_prev[i]) * inv_dt - v[i]);
        q_prev[i] = q[i];
    }
    release(&b);
    Py_RETURN_NONE;
}

/* state_within_limits(q, qd, q_prev, dt, interval, lower, upper, velocity_limit) */
static PyObject *state_within_limits(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    Py_ssize_t n = -1;
    double dt, interval;
    if (!arguments(nargs, 8, "state_within_limits") || !number(args[3], &dt)
        || !number(args[4], &interval)) {
        return NULL;
    }
    Buffers b = {.held = 0};
    const double *q = array(&b, args, 0, &n, 1, false, "q");
    const double *qd = q ? array(&b, args, 1, &n, 1, false, "qd") : NULL;
    const double *q_prev = qd ? array(&b, args, 2, &n, 1, false, "q_prev") : NULL;
    const double *lower = q_prev ? array(&b, args, 5, &n, 1, false, "lower") : NULL;
    const double *upper = lower ? array(&b, args, 6, &n, 1, false, "upper") : NULL;
    const double *v_max = upper ? array(&b, args, 7, &n, 1, false, "velocity_limit") : NULL;
    if (v_max == NULL) {
        release(&b);
        return NULL;
    }
    bool within = true;
    for (Py_ssize_t i = 0; i < n && within; i++) {
        double x = q[i], v = qd[i], ahead = x + v * dt;
        /* every comparison with a NaN is false: a NaN anywhere fails */
        within = lower[i] <= x && x <= upper[i] && lower[i] <= ahead && ahead <= upper[i]
                 && fabs(v) <= v_max[i] && fabs(x - q_prev[i]) <= v_max[i] * interval;
    }
    release(&b);
    return PyBool_FromLong(within);
}

/* all_within(value, bound): every |value| <= bound */
static PyObject *all_within(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    Py_ssize_t n = -1;
    if (!arguments(nargs, 2, "all_within")) {
        return NULL;
    }
    Buffers b = {.held = 0};
    const double *value = array(&b, args, 0, &n, 1, false, "value");
    const double *bound = value ? array(&b, args, 1, &n, 1, false, "bound") : NULL;
    if (bound == NULL) {
        release(&b);
        return NULL;
    }
    bool within = true;
    for (Py_ssize_t i = 0; i < n && within; i++) {
        within = fabs(value[i]) <= bound[i];
    }
    release(&b);
    return PyBool_FromLong(within);
}

/* all_finite(value) */
static PyObject *all_finite(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    Py_ssize_t n = -1;
    if (!arguments(nargs, 1, "all_finite")) {
        return NULL;
    }
    Buffers b = {.held = 0};
    const double *value = array(&b, args, 0, &n, 1, false, "value");
    if (value == NULL) {
        release(&b);
        return NULL;
    }
    bool finite = true;
    for (Py_ssize_t i = 0; i < n && finite; i++) {
        finite = isfinite(value[i]);
    }
    release(&b);
    return PyBool_FromLong(finite);
}

/* limit_command(tau, previous, limit, rate, interval, out) -> int */
static PyObject *limit_command(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    Py_ssize_t n = -1;
    double interval;
    if (!arguments(nargs, 6, "limit_command") || !number(args[4], &interval)) {
        return NULL;
    }
    Buffers b = {.held = 0};
    const double *tau = array(&b, args, 0, &n, 1, false, "tau");
    const double *previous = tau ? array(&b, args, 1, &n, 1, false, "previous") : NULL;
    const double *limit = previous ? array(&b, args, 2, &n, 1, false, "limit") : NULL;
    const double *rate = limit ? array(&b, args, 3, &n, 1, false, "rate") : NULL;
    double *out = rate ? array(&b, args, 5, &n, 1, true, "out") : NULL;
    if (out == NULL) {
        release(&b);
        return NULL;
    }
    long limited = 0;
    for (Py_ssize_t i = 0; i < n; i++) {
        if (!isfinite(tau[i])) {
            limited = -1;
            break;
        }
        double step = rate[i] * interval;
        double low = py_max(-limit[i], previous[i] - step);
        double high = py_min(limit[i], previous[i] + step);
        double x = tau[i];
        double y = x < low ? low : x > high ? high : x;
        out[i] = y;
        limited += y != x;
    }
    release(&b);
    return PyLong_FromLong(limited);
}

static PyMethodDef methods[] = {
    {"drive_envelope", (PyCFunction)(void (*)(void))drive_envelope, METH_FASTCALL, NULL},
    {"drive_clamp", (PyCFunction)(void (*)(void))drive_clamp, METH_FASTCALL, NULL},
    {"gear_output", (PyCFunction)(void (*)(void))gear_output, METH_FASTCALL, NULL},
    {"joint_torque", (PyCFunction)(void (*)(void))joint_torque, METH_FASTCALL, NULL},
    {"advance", (PyCFunction)(void (*)(void))advance, METH_FASTCALL, NULL},
    {"encoder_reading", (PyCFunction)(void (*)(void))encoder_reading, METH_FASTCALL, NULL},
    {"filtered_velocity", (PyCFunction)(void (*)(void))filtered_velocity, METH_FASTCALL, NULL},
    {"state_within_limits", (PyCFunction)(void (*)(void))state_within_limits, METH_FASTCALL,
     NULL},
    {"all_within", (PyCFunction)(void (*)(void))all_within, METH_FASTCALL, NULL},
    {"all_finite", (PyCFunction)(void (*)(void))all_finite, METH_FASTCALL, NULL},
    {"limit_command", (PyCFunction)(void (*)(void))limit_command, METH_FASTCALL, NULL},
    {NULL, NULL, 0, NULL},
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
