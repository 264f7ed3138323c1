/* The Allan variance's record-length loops (gyro_allan.core.allan), the simulator's
 * rate-ramp filter and the motion check's batch medians, compiled by setup.py when the
 * package is installed.
 *
 * Written by hand in C, not numba, for the start-up: these loops were numba kernels
 * cached on disk, and every process that computed one Allan curve paid numba's import
 * and its first dispatch (0.2 s + 0.1 s of decorators + 0.2 s to load the first cached
 * kernel, measured with -X importtime and perf_counter), half a second of one core
 * before the first sum; this module imports in 0.3 ms (by hand). The loops are as fast
 * as the numba ones (bench/bench_kernels.py times both in one run).
 *
 * The Allan functions take 1-D float64 buffers of any stride (a row-major Imu record's
 * column is strided by six), check them, and release the GIL while they loop, so
 * allan.second_difference_sums runs pieces of one record on a thread pool. The
 * simulator's second-order rate-ramp filter (core/simulate.py), numba's other kernel,
 * moved here with them so that no path imports numba. Two loops were numpy
 * until they showed in a profile of the 10 h, 1 kHz analysis (by hand): the angle record
 * (angle_sums: numpy's mean, its refinement and a chunked cumsum, 0.29 s of one core an
 * axis) and the medians of a record's fixed-size batches for the motion check of a bag
 * (batch_medians, recording.find_motion: numpy.median over a (batches, step) view, 1.44 s
 * of the read for three gyro axes in 10 s batches; a copy, a two-point partition and a
 * mean per row).
 *
 * Overlapping Allan variance: sum_k (x[k+2m] - 2 x[k+m] + x[k])^2 (IEEE Std 952-1997
 * eq. C.14; NIST SP 1065 eq. 11).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* terms per block of overlapping_sums (256 KiB of x) */
#define BLOCK 32768

/* x86-64: one clone per vector width, picked when the module loads (glibc ifunc); the
 * build needs no -march flag, so an installed package runs on any x86-64 */
#if defined(__x86_64__) && defined(__linux__) && !defined(__clang__) && __GNUC__ >= 11
#define VECTOR_CLONES __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))
#else
#define VECTOR_CLONES
#endif

/* A 1-D float64 view: first element and stride in elements. */
typedef struct {
    Py_buffer view;
    const double *data;
    Py_ssize_t n, step;
} Series;

static int series_get(PyObject *obj, Series *s, const char *what) {
    if (PyObject_GetBuffer(obj, &s->view, PyBUF_STRIDES | PyBUF_FORMAT) < 0) return -1;
    if (s->view.ndim != 1 || s->view.format == NULL || strcmp(s->view.format, "d") != 0 ||
        s->view.strides[0] % (Py_ssize_t)sizeof(double) != 0) {
        PyErr_Format(PyExc_TypeError, "%s must be a 1-D float64 array", what);
        PyBuffer_Release(&s->view);
        return -1;
    }
    s->data = (const double *)s->view.buf;
    s->n = s->view.shape[0];
    s->step = s->view.strides[0] / (Py_ssize_t)sizeof(double);
    return 0;
}

/* sum ((x[k+2m] - x[k+m]) - (x[k+m] - x[k]))^2 over k = a..b-1 of a contiguous x, in
 * LANES independent partial sums (vector registers: one chain of additions would wait on
 * its own latency), added at the end. setup.py allows reassociation as numba's fastmath
 * did: the summation order differs from a plain loop's by ~1e-15 relative. Timed against
 * the numba kernel it replaces (2.16 M samples, 73 taus, one thread, by hand): 0.023 s
 * each; a single accumulator took 0.030 s. */
#define LANES 16
VECTOR_CLONES
static double overlapping_sum(const double *x, Py_ssize_t m, Py_ssize_t a, Py_ssize_t b) {
    const double *far = x + 2 * m + a, *mid = x + m + a, *near = x + a;
    double acc[LANES] = {0.0};
    const Py_ssize_t n = b - a;
    Py_ssize_t k = 0;
    for (; k + LANES <= n; k += LANES) {
        for (int j = 0; j < LANES; j++) {
            const double d = (far[k + j] - mid[k + j]) - (mid[k + j] - near[k + j]);
            acc[j] += d * d;
        }
    }
    double total = 0.0;
    for (; k < n; k++) {
        const double d = (far[k] - mid[k]) - (mid[k] - near[k]);
        total += d * d;
    }
    for (int j = 0; j < LANES; j++) total += acc[j];
    return total;
}

PyDoc_STRVAR(overlapping_sums_doc,
"overlapping_sums(x, ms, lo, hi, out)\n--\n\n"
"out[i] = sum over k in [lo, min(hi, len(x) - 2 ms[i])) of the squared second difference of\n"
"the contiguous float64 x at lag ms[i] (int64). A cache-sized block of k at a time for all\n"
"taus: the block's x[k] stays in cache while each tau streams x[k+m] and x[k+2m].");

static PyObject *overlapping_sums(PyObject *self, PyObject *args) {
    PyObject *xo, *mo, *oo;
    Py_ssize_t lo, hi;
    Py_buffer mb, ob;
    Series xs;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOnnO", &xo, &mo, &lo, &hi, &oo)) return NULL;
    if (series_get(xo, &xs, "x") < 0) return NULL;
    if (xs.step != 1) {
        PyBuffer_Release(&xs.view);
        PyErr_SetString(PyExc_TypeError, "x must be contiguous");
        return NULL;
    }
    if (PyObject_GetBuffer(mo, &mb, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) {
        PyBuffer_Release(&xs.view);
        return NULL;
    }
    if (PyObject_GetBuffer(oo, &ob, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_FORMAT) < 0) {
        PyBuffer_Release(&xs.view);
        PyBuffer_Release(&mb);
        return NULL;
    }
    const Py_ssize_t nm = mb.len / (Py_ssize_t)sizeof(long long);
    int ok = mb.itemsize == 8 && (strcmp(mb.format, "q") == 0 || strcmp(mb.format, "l") == 0) &&
             ob.itemsize == 8 && strcmp(ob.format, "d") == 0 && ob.len == mb.len && lo >= 0;
    const long long *ms = (const long long *)mb.buf;
    for (Py_ssize_t i = 0; ok && i < nm; i++) ok = ms[i] >= 1;
    if (!ok) {
        PyBuffer_Release(&xs.view);
        PyBuffer_Release(&mb);
        PyBuffer_Release(&ob);
        PyErr_SetString(PyExc_ValueError, "ms must be int64 >= 1, out float64 of the same length, lo >= 0");
        return NULL;
    }
    const double *x = xs.data;
    const Py_ssize_t nx = xs.n;
    double *out = (double *)ob.buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < nm; i++) out[i] = 0.0;
    for (Py_ssize_t b0 = lo; b0 < hi; b0 += BLOCK) {
        const Py_ssize_t b1 = hi - b0 > BLOCK ? b0 + BLOCK : hi;
        for (Py_ssize_t i = 0; i < nm; i++) {
            Py_ssize_t stop = nx - 2 * (Py_ssize_t)ms[i];
            if (b1 < stop) stop = b1;
            if (b0 < stop) out[i] += overlapping_sum(x, (Py_ssize_t)ms[i], b0, stop);
        }
    }
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&xs.view);
    PyBuffer_Release(&mb);
    PyBuffer_Release(&ob);
    Py_RETURN_NONE;
}

/* sum d^2 and d^4 of the first differences d of y, each sample scaled by inv_k first */
VECTOR_CLONES
static void power_sums(const double *y, Py_ssize_t n, Py_ssize_t step, double inv_k, double *s2, double *s4) {
    double a2 = 0.0, a4 = 0.0;
    if (step == 1) {
        for (Py_ssize_t k = 0; k + 1 < n; k++) {
            const double d = y[k + 1] * inv_k - y[k] * inv_k;
            const double d2 = d * d;
            a2 += d2;
            a4 += d2 * d2;
        }
    } else {
        for (Py_ssize_t k = 0; k + 1 < n; k++) {
            const double d = y[(k + 1) * step] * inv_k - y[k * step] * inv_k;
            const double d2 = d * d;
            a2 += d2;
            a4 += d2 * d2;
        }
    }
    *s2 = a2;
    *s4 = a4;
}

PyDoc_STRVAR(lag1_power_sums_doc,
"lag1_power_sums(y, inv_k) -> (sum d^2, sum d^4)\n--\n\n"
"Over the first differences d = y[k+1] inv_k - y[k] inv_k of the float64 y (inv_k an exact\n"
"power of two, so no difference overflows); one pass, no temporaries.");

static PyObject *lag1_power_sums(PyObject *self, PyObject *args) {
    PyObject *yo;
    double inv_k, s2 = 0.0, s4 = 0.0;
    Series ys;
    (void)self;
    if (!PyArg_ParseTuple(args, "Od", &yo, &inv_k)) return NULL;
    if (series_get(yo, &ys, "y") < 0) return NULL;
    Py_BEGIN_ALLOW_THREADS
    power_sums(ys.data, ys.n, ys.step, inv_k, &s2, &s4);
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&ys.view);
    return Py_BuildValue("dd", s2, s4);
}

PyDoc_STRVAR(smallest_step_doc,
"smallest_step(y, inv_k) -> float\n--\n\n"
"The least nonzero |y[k+1] inv_k - y[k] inv_k| of the float64 y, inf when no two samples\n"
"differ. On the samples, not the angle sums: equal samples give exactly 0, as a quantised\n"
"output does.");

static PyObject *smallest_step(PyObject *self, PyObject *args) {
    PyObject *yo;
    double inv_k, best = INFINITY;
    Series ys;
    (void)self;
    if (!PyArg_ParseTuple(args, "Od", &yo, &inv_k)) return NULL;
    if (series_get(yo, &ys, "y") < 0) return NULL;
    const double *y = ys.data;
    const Py_ssize_t n = ys.n, step = ys.step;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t k = 0; k + 1 < n; k++) {
        const double a = fabs(y[(k + 1) * step] * inv_k - y[k * step] * inv_k);
        if (0.0 < a && a < best) best = a;
    }
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&ys.view);
    return PyFloat_FromDouble(best);
}

/* Selection for batch_medians: a[k] becomes the k-th smallest of a[0..n) and everything
 * before it <= a[k] (Hoare's FIND). Each round partitions without branches (Lomuto's scheme
 * with an unconditional swap and a conditional step: on random samples a branch per element
 * mispredicts half the time, which made a Hoare partition no faster than numpy.median), first
 * on x < pivot and, when k lies at or beyond that, the rest on x <= pivot, so repeated
 * values (a quantised output) end a round instead of degrading it. Pivot: the median of
 * three. After 2 log2(n) + 8 rounds the rest is sorted: O(n) expected, O(n log n) at worst. */
static int cmp_double(const void *p, const void *q) {
    const double a = *(const double *)p, b = *(const double *)q;
    return (a > b) - (a < b);
}

static Py_ssize_t partition_below(double *a, Py_ssize_t lo, Py_ssize_t hi, double pivot, int or_equal) {
    Py_ssize_t s = lo;
    for (Py_ssize_t i = lo; i <= hi; i++) {
        const double x = a[i];
        a[i] = a[s];
        a[s] = x;
        s += or_equal ? (x <= pivot) : (x < pivot);
    }
    return s;       /* a[lo..s) below (or equal to) the pivot, a[s..hi] not */
}

static void select_kth(double *a, Py_ssize_t n, Py_ssize_t k) {
    Py_ssize_t lo = 0, hi = n - 1;
    int rounds = 8;
    for (Py_ssize_t m = n; m > 1; m >>= 1) rounds += 2;
    while (hi > lo) {
        if (--rounds < 0) {
            qsort(a + lo, (size_t)(hi - lo + 1), sizeof(double), cmp_double);
            return;
        }
        const double p = a[lo], q = a[lo + (hi - lo) / 2], r = a[hi];
        const double pivot = p < q ? (q < r ? q : (p < r ? r : p)) : (p < r ? p : (q < r ? r : q));
        const Py_ssize_t below = partition_below(a, lo, hi, pivot, 0);
        if (k < below) {
            hi = below - 1;
            continue;
        }
        const Py_ssize_t upto = partition_below(a, below, hi, pivot, 1);
        if (k < upto) return;          /* a[below..upto) all equal the pivot */
        lo = upto;
    }
}

PyDoc_STRVAR(batch_medians_doc,
"batch_medians(y, step, first, out)\n--\n\n"
"out[j] = the median of the step samples y[(first + j) step : (first + j + 1) step] of the\n"
"float64 y (any stride), for j < len(out): numpy.median's value (the mean of the two middle\n"
"samples of an even batch; nan if the batch holds a nan), by selection on a copy of each\n"
"batch. Releases the GIL, so pieces of a record run on threads.");

static PyObject *batch_medians(PyObject *self, PyObject *args) {
    PyObject *yo, *oo;
    Py_ssize_t step, first;
    Py_buffer ob;
    Series ys;
    (void)self;
    if (!PyArg_ParseTuple(args, "OnnO", &yo, &step, &first, &oo)) return NULL;
    if (series_get(yo, &ys, "y") < 0) return NULL;
    if (PyObject_GetBuffer(oo, &ob, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_FORMAT) < 0) {
        PyBuffer_Release(&ys.view);
        return NULL;
    }
    const Py_ssize_t nb = ob.len / (Py_ssize_t)sizeof(double);
    if (ob.format == NULL || strcmp(ob.format, "d") != 0 || step < 1 || first < 0 || (first + nb) * step > ys.n) {
        PyBuffer_Release(&ys.view);
        PyBuffer_Release(&ob);
        PyErr_SetString(PyExc_ValueError, "out must be float64, step >= 1, first >= 0, and the batches inside y");
        return NULL;
    }
    double *buf = PyMem_RawMalloc((size_t)step * sizeof(double));
    if (buf == NULL) {
        PyBuffer_Release(&ys.view);
        PyBuffer_Release(&ob);
        return PyErr_NoMemory();
    }
    const double *y = ys.data;
    const Py_ssize_t ystep = ys.step;
    double *out = (double *)ob.buf;
    Py_BEGIN_ALLOW_THREADS
    const Py_ssize_t k = step / 2;
    for (Py_ssize_t j = 0; j < nb; j++) {
        const double *src = y + (first + j) * step * ystep;
        int nan = 0;
        for (Py_ssize_t i = 0; i < step; i++) {
            const double v = src[i * ystep];
            nan |= v != v;
            buf[i] = v;
        }
        if (nan) {
            out[j] = NAN;
            continue;
        }
        select_kth(buf, step, k);
        double med = buf[k];
        if (step % 2 == 0) {
            double below = buf[0];                  /* the lower middle: the largest before k */
            for (Py_ssize_t i = 1; i < k; i++) below = buf[i] > below ? buf[i] : below;
            med = (below + med) / 2.0;
        }
        out[j] = med;
    }
    Py_END_ALLOW_THREADS
    PyMem_RawFree(buf);
    PyBuffer_Release(&ys.view);
    PyBuffer_Release(&ob);
    Py_RETURN_NONE;
}

/* A C-contiguous float64 buffer of exactly `count` elements (writable if asked). */
static int f64_get(PyObject *obj, Py_buffer *b, Py_ssize_t count, int writable, const char *what) {
    if (PyObject_GetBuffer(obj, b, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0)) < 0)
        return -1;
    if (b->format == NULL || strcmp(b->format, "d") != 0 || b->len != count * (Py_ssize_t)sizeof(double)) {
        PyErr_Format(PyExc_TypeError, "%s must be C-contiguous float64 with %zd elements", what, count);
        PyBuffer_Release(b);
        return -1;
    }
    return 0;
}

/* sum of y[k] inv_k - shift over a strided y, in LANES partial sums; compiled without
 * reassociation (the lanes are written out, so they still fill vector registers), which
 * keeps the same order of operations for every stride: a column and its contiguous copy
 * give the same mean, bit for bit */
VECTOR_CLONES __attribute__((optimize("no-associative-math")))
static double scaled_sum(const double *y, Py_ssize_t n, Py_ssize_t step, double inv_k, double shift) {
    double acc[LANES] = {0.0};
    Py_ssize_t k = 0;
    if (step == 1) {
        for (; k + LANES <= n; k += LANES)
            for (int j = 0; j < LANES; j++) acc[j] += y[k + j] * inv_k - shift;
    } else {
        for (; k + LANES <= n; k += LANES)
            for (int j = 0; j < LANES; j++) acc[j] += y[(k + j) * step] * inv_k - shift;
    }
    double total = 0.0;
    for (; k < n; k++) total += y[k * step] * inv_k - shift;
    for (int j = 0; j < LANES; j++) total += acc[j];
    return total;
}

PyDoc_STRVAR(angle_sums_doc,
"angle_sums(y, inv_k, chunk, x) -> mean\n--\n\n"
"The angle sums x[k] = sum_{i<k} (y[i] inv_k - mean), k = 0..n, of the float64 y (any stride)\n"
"into the contiguous float64 x of n + 1 elements, and the mean of y inv_k they removed: the\n"
"mean from a sum in partial sums plus one refinement pass over y inv_k - mean (which removes\n"
"the first sum's rounding); the running sum restarts every chunk samples and adds the\n"
"chunk's offset once per point (allan.angle_from_rate). inv_k is an exact power of two.");

static PyObject *angle_sums(PyObject *self, PyObject *args) {
    PyObject *yo, *xo;
    double inv_k;
    Py_ssize_t chunk;
    Py_buffer xb;
    Series ys;
    (void)self;
    if (!PyArg_ParseTuple(args, "OdnO", &yo, &inv_k, &chunk, &xo)) return NULL;
    if (series_get(yo, &ys, "y") < 0) return NULL;
    if (ys.n < 1 || chunk < 1) {
        PyBuffer_Release(&ys.view);
        PyErr_SetString(PyExc_ValueError, "y must hold a sample and chunk must be >= 1");
        return NULL;
    }
    if (f64_get(xo, &xb, ys.n + 1, 1, "x") < 0) {
        PyBuffer_Release(&ys.view);
        return NULL;
    }
    const double *y = ys.data;
    const Py_ssize_t n = ys.n, step = ys.step;
    double *x = (double *)xb.buf, mu;
    Py_BEGIN_ALLOW_THREADS
    mu = scaled_sum(y, n, step, inv_k, 0.0) / (double)n;
    mu += scaled_sum(y, n, step, inv_k, mu) / (double)n;
    double carry = 0.0;
    x[0] = 0.0;
    for (Py_ssize_t a = 0; a < n; a += chunk) {
        const Py_ssize_t b = n - a > chunk ? a + chunk : n;
        double run = 0.0;
        for (Py_ssize_t i = a; i < b; i++) {
            run += y[i * step] * inv_k - mu;
            x[i + 1] = run + carry;
        }
        carry = x[b];
    }
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&xb);
    PyBuffer_Release(&ys.view);
    return PyFloat_FromDouble(mu);
}

PyDoc_STRVAR(second_order_run_doc,
"second_order_run(phi, chol, state, z, n_sub, y)\n--\n\n"
"The second-order rate-ramp filter over n = len(y) steps (gyro_allan.core.simulate): with\n"
"w = chol z[k] (3x3 times the k-th row of the (n, 3) z), (x, v) <- phi[:2, :2] (x, v) + w[:2]\n"
"and y[k] = (phi[2, :2] (x, v) + w[2]) / n_sub, from the 2-element state, which is updated.\n"
"A 2-state recursion has no vectorised numpy form; a Python loop would take minutes for\n"
"10 h at 1 kHz.");

static PyObject *second_order_run(PyObject *self, PyObject *args) {
    PyObject *po, *co, *so, *zo, *yo;
    Py_ssize_t n_sub;
    Py_buffer pb, cb, sb, zb, yb;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOOnO", &po, &co, &so, &zo, &n_sub, &yo)) return NULL;
    if (PyObject_GetBuffer(yo, &yb, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE) < 0) return NULL;
    const Py_ssize_t n = yb.len / (Py_ssize_t)sizeof(double);
    if (yb.format == NULL || strcmp(yb.format, "d") != 0 || n_sub < 1) {
        PyBuffer_Release(&yb);
        PyErr_SetString(PyExc_TypeError, "y must be C-contiguous float64 and n_sub >= 1");
        return NULL;
    }
    if (f64_get(po, &pb, 9, 0, "phi") < 0) goto fail_y;
    if (f64_get(co, &cb, 9, 0, "chol") < 0) goto fail_p;
    if (f64_get(so, &sb, 2, 1, "state") < 0) goto fail_c;
    if (f64_get(zo, &zb, 3 * n, 0, "z") < 0) goto fail_s;
    const double *phi = pb.buf, *c = cb.buf, *z = zb.buf;
    double *state = sb.buf, *y = yb.buf;
    const double div = (double)n_sub;
    Py_BEGIN_ALLOW_THREADS
    double x = state[0], v = state[1];
    for (Py_ssize_t k = 0; k < n; k++) {
        const double *zk = z + 3 * k;
        const double w0 = c[0] * zk[0] + c[1] * zk[1] + c[2] * zk[2];
        const double w1 = c[3] * zk[0] + c[4] * zk[1] + c[5] * zk[2];
        const double w2 = c[6] * zk[0] + c[7] * zk[1] + c[8] * zk[2];
        const double nx = phi[0] * x + phi[1] * v + w0;
        const double nv = phi[3] * x + phi[4] * v + w1;
        y[k] = (phi[6] * x + phi[7] * v + w2) / div;
        x = nx;
        v = nv;
    }
    state[0] = x;
    state[1] = v;
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&zb);
    PyBuffer_Release(&sb);
    PyBuffer_Release(&cb);
    PyBuffer_Release(&pb);
    PyBuffer_Release(&yb);
    Py_RETURN_NONE;
fail_s:
    PyBuffer_Release(&sb);
fail_c:
    PyBuffer_Release(&cb);
fail_p:
    PyBuffer_Release(&pb);
fail_y:
    PyBuffer_Release(&yb);
    return NULL;
}

static PyMethodDef methods[] = {
    {"overlapping_sums", overlapping_sums, METH_VARARGS, overlapping_sums_doc},
    {"lag1_power_sums", lag1_power_sums, METH_VARARGS, lag1_power_sums_doc},
    {"smallest_step", smallest_step, METH_VARARGS, smallest_step_doc},
    {"second_order_run", second_order_run, METH_VARARGS, second_order_run_doc},
    {"batch_medians", batch_medians, METH_VARARGS, batch_medians_doc},
    {"angle_sums", angle_sums, METH_VARARGS, angle_sums_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_kernels", "The Allan variance's record-length loops (see _kernels.c).", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__kernels(void) { return PyModule_Create(&module); }
