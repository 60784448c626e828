/* The joint estimator's fit for one start-up, in C: amtlog.estimate.core.constant_fit_numpy line by line.
 *
 * Why C: the fit is a few hundred small array operations and three scalar Kalman (Riccati)
 * loops per start-up; numpy's per-call overhead, not arithmetic, made it 2.9 ms a start-up
 * (docs/performance.md).  Here it is about 0.1 ms.  The Python version stays the reference:
 * tests/test_jointfit.py checks that both give the same fit, and amtlog falls back to it when
 * this module was not built (AMTLOG_PURE_PYTHON=1 forces it).
 *
 * Only the CPython API and the buffer protocol are used (no numpy headers): arrays arrive as
 * contiguous float64 buffers.  Built with -ffp-contract=off so that no multiply-add is fused and
 * the arithmetic is numpy's, operation by operation.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#ifndef M_PI /* POSIX, not C99 */
#define M_PI 3.14159265358979323846
#endif

#define READING_FLOOR_RAD_S 1e-3
#define CONSTRAINT_ITERATIONS 30
#define WEIGHT_REFINEMENTS 2
/* 10^4 s of fine grid: a start-up ends 600 s after gear-in at the latest (segment.py) */
#define MAX_FINE_POINTS 1e7
/* a scratch area grown beyond this is given back after the call */
#define SCRATCH_KEPT_BYTES (16u << 20)

typedef Py_ssize_t idx;

/* One scratch area, kept between calls and grown as needed: a start-up's fit needs a few
 * hundred kB, which malloc would map and unmap (and the kernel zero) on every call.  The
 * functions hold the GIL throughout, so one area serves them all. */
static void *scratch = NULL;
static size_t scratch_bytes = 0;

static void *scratch_of(size_t bytes)
{
    if (bytes > scratch_bytes) {
        void *p = realloc(scratch, bytes);
        if (p == NULL)
            return NULL;
        scratch = p;
        scratch_bytes = bytes;
    }
    return scratch;
}

/* after a call: an area grown past SCRATCH_KEPT_BYTES (a pathological start-up) is freed */
static void scratch_trim(void)
{
    if (scratch_bytes > SCRATCH_KEPT_BYTES) {
        free(scratch);
        scratch = NULL;
        scratch_bytes = 0;
    }
}

/* numpy.interp's value at x in [xp[lo], xp[lo + 1]) (its exact-hit and nan rules) */
static double between(double x, const double *xp, const double *fp, idx lo)
{
    if (xp[lo] == x)
        return fp[lo];
    double slope = (fp[lo + 1] - fp[lo]) / (xp[lo + 1] - xp[lo]);
    double r = slope * (x - xp[lo]) + fp[lo];
    if (isnan(r)) {
        r = slope * (x - xp[lo + 1]) + fp[lo + 1];
        if (isnan(r) && fp[lo] == fp[lo + 1])
            r = fp[lo];
    }
    return r;
}

/* numpy.interp at one point (its binary search, end values and exact-hit rule) */
static double interp1(double x, const double *xp, const double *fp, idx n)
{
    if (isnan(x))
        return x;
    if (x < xp[0])
        return fp[0];
    if (x >= xp[n - 1])
        return fp[n - 1];
    idx lo = 0, hi = n - 1; /* xp[lo] <= x < xp[hi] */
    while (hi - lo > 1) {
        idx mid = lo + (hi - lo) / 2;
        if (xp[mid] <= x)
            lo = mid;
        else
            hi = mid;
    }
    return between(x, xp, fp, lo);
}

/* interp1 on the fine grid, whose points are t0 + i*delta (nearly: numpy.arange's rounding):
 * the bracketing index is computed, then corrected against the grid's own values, so the
 * result is interp1's exactly */
static double interp_grid(double x, const double *xp, const double *fp, idx n, double delta)
{
    if (isnan(x) || x < xp[0] || x >= xp[n - 1])
        return interp1(x, xp, fp, n);
    double g = floor((x - xp[0]) / delta);
    idx lo = g < 0 ? 0 : (g > (double)(n - 2) ? n - 2 : (idx)g);
    while (lo > 0 && xp[lo] > x)
        lo--;
    while (lo + 1 < n - 1 && xp[lo + 1] <= x)
        lo++;
    return between(x, xp, fp, lo);
}

/* the first time where y reaches level at or after index i_from (linear between samples);
 * estimate._crossing with allowed = (t >= t_start), which is a suffix of the grid.
 * ``peak`` is the running maximum of y from i_from: the first index where it reaches level is
 * the first where y does, and it is nondecreasing, so a bisection finds it */
static double crossing(const double *t, const double *y, const double *peak, idx n, double level,
                       idx i_from)
{
    if (i_from >= n || !(peak[n - 1] >= level))
        return NAN;
    idx lo = i_from, hi = n - 1; /* the answer lies in [lo, hi] */
    while (lo < hi) {
        idx mid = lo + (hi - lo) / 2;
        if (peak[mid] >= level)
            hi = mid;
        else
            lo = mid + 1;
    }
    idx i = lo;
    if (i == 0 || i == i_from || y[i] == y[i - 1])
        return t[i];
    return t[i - 1] + (level - y[i - 1]) / (y[i] - y[i - 1]) * (t[i] - t[i - 1]);
}

/* inverse of a p x p matrix (p <= 3) by Gauss-Jordan with partial pivoting; 0 if singular */
static int invert(const double *a, double *inv, int p)
{
    double m[3][6];
    for (int i = 0; i < p; i++)
        for (int j = 0; j < 2 * p; j++)
            m[i][j] = j < p ? a[i * p + j] : (j - p == i ? 1.0 : 0.0);
    for (int c = 0; c < p; c++) {
        int piv = c;
        for (int i = c + 1; i < p; i++)
            if (fabs(m[i][c]) > fabs(m[piv][c]))
                piv = i;
        if (m[piv][c] == 0.0)
            return 0;
        if (piv != c)
            for (int j = 0; j < 2 * p; j++) {
                double tmp = m[c][j];
                m[c][j] = m[piv][j];
                m[piv][j] = tmp;
            }
        double d = m[c][c];
        for (int j = 0; j < 2 * p; j++)
            m[c][j] /= d;
        for (int i = 0; i < p; i++) {
            if (i == c)
                continue;
            double f = m[i][c];
            for (int j = 0; j < 2 * p; j++)
                m[i][j] -= f * m[c][j];
        }
    }
    for (int i = 0; i < p; i++)
        for (int j = 0; j < p; j++)
            inv[i * p + j] = m[i][p + j];
    return 1;
}

/* normal equations of z = [X | y] (n x 4, row-major): gram = X^T X, cross = X^T y */
static void normal_equations(const double *z, idx n, double gram[9], double cross[3])
{
    /* in locals: sums through the output pointers would be stored and reloaded every row */
    double g00 = 0, g01 = 0, g02 = 0, g11 = 0, g12 = 0, g22 = 0, c0 = 0, c1 = 0, c2 = 0;
    for (idx k = 0; k < n; k++) {
        const double *r = z + 4 * k;
        g00 += r[0] * r[0];
        g01 += r[0] * r[1];
        g02 += r[0] * r[2];
        g11 += r[1] * r[1];
        g12 += r[1] * r[2];
        g22 += r[2] * r[2];
        c0 += r[0] * r[3];
        c1 += r[1] * r[3];
        c2 += r[2] * r[3];
    }
    gram[0] = g00, gram[1] = g01, gram[2] = g02;
    gram[3] = g01, gram[4] = g11, gram[5] = g12;
    gram[6] = g02, gram[7] = g12, gram[8] = g22;
    cross[0] = c0, cross[1] = c1, cross[2] = c2;
}

/* least squares of z = [X | y]: theta, cov = (X^T X)^-1 and the sum of squared residuals */
static int least_squares(const double *z, idx n, double theta[3], double cov[9], double *ssr)
{
    double gram[9], cross[3];
    normal_equations(z, n, gram, cross);
    if (!invert(gram, cov, 3))
        return 0;
    for (int i = 0; i < 3; i++)
        theta[i] = cov[3 * i] * cross[0] + cov[3 * i + 1] * cross[1] + cov[3 * i + 2] * cross[2];
    double s = 0.0;
    for (idx k = 0; k < n; k++) {
        const double *r = z + 4 * k;
        double e = r[3] - (r[0] * theta[0] + r[1] * theta[1] + r[2] * theta[2]);
        s += e * e;
    }
    *ssr = s;
    return 1;
}

typedef struct {
    idx n, nf, i_moving;
    const double *lat, *t_obs;
    double t_half;
    double *z;        /* n x 4: [f_mean, -(t_obs - t_half), 1, speed] */
    double *drive_obs, *s_obs;
    double *tf, *xf, *drive, *big_f, *walk, *peak;
    double delta; /* the grid's step as numpy.arange takes it */
} Problem;

/* rls.whiten_random_walk of z with the weights core.constant_fit_numpy's whiten gives for theta */
static void whiten(const Problem *pb, const double theta[3], double walk0, double *out)
{
    idx n = pb->n;
    double p_post = 0.0, wk_prev = 0.0;
    double mean[4] = {0.0, 0.0, 0.0, 0.0};
    for (idx k = 0; k < n; k++) {
        double acc = theta[0] * pb->drive_obs[k] - theta[1];
        double al = acc * pb->lat[k];
        double q = al * al / 12.0 + READING_FLOOR_RAD_S * READING_FLOOR_RAD_S;
        double ds = pb->s_obs[k] - walk0;
        double wk = theta[0] * theta[0] * (ds > 0.0 || isnan(ds) ? ds : 0.0); /* np.maximum */
        double p = p_post + (wk - wk_prev);
        wk_prev = wk;
        p_post = p * q / (p + q);
        double v = p + q;
        double gain = p / v;
        double sv = sqrt(v);
        const double *zk = pb->z + 4 * k;
        double *ok = out + 4 * k;
        for (int c = 0; c < 4; c++) {
            ok[c] = (zk[c] - mean[c]) / sv;
            mean[c] = (1.0 - gain) * mean[c] + gain * zk[c];
        }
    }
}

typedef struct {
    double theta[2], cov[4], ssr, m_last;  /* m_last: F(t0) of the constraint, row 3 of M */
    double m_t;                            /* t0 - t_half, row 3 of M */
} Constrained;

/* the breakaway-constrained fit on whitened z (core.constant_fit_numpy's constrained) */
static int constrained(const Problem *pb, const double *zw, double lam, Constrained *out)
{
    double gram[9], cross[3];
    normal_equations(zw, pb->n, gram, cross);
    double th[2] = {NAN, NAN}, cov[4] = {NAN, NAN, NAN, NAN}, f0 = NAN, dt0 = NAN;
    for (int it = 0; it < CONSTRAINT_ITERATIONS; it++) {
        double tz = crossing(pb->tf, pb->drive, pb->peak, pb->nf, lam, pb->i_moving);
        if (!isfinite(tz))
            return 0;
        f0 = -interp_grid(tz, pb->tf, pb->big_f, pb->nf, pb->delta);
        dt0 = tz - pb->t_half;
        /* M = [[1, 0], [0, 1], [f0, dt0]]: A = M^T gram M, c = M^T cross */
        double g[3][3];
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++)
                g[i][j] = gram[3 * i + j];
        double gm[3][2];
        for (int i = 0; i < 3; i++) {
            gm[i][0] = g[i][0] + g[i][2] * f0;
            gm[i][1] = g[i][1] + g[i][2] * dt0;
        }
        double a[4];
        for (int j = 0; j < 2; j++) {
            a[0 * 2 + j] = gm[0][j] + f0 * gm[2][j];
            a[1 * 2 + j] = gm[1][j] + dt0 * gm[2][j];
        }
        double c0 = cross[0] + f0 * cross[2], c1 = cross[1] + dt0 * cross[2];
        if (!invert(a, cov, 2))
            return 0;
        th[0] = cov[0] * c0 + cov[1] * c1;
        th[1] = cov[2] * c0 + cov[3] * c1;
        if (!(th[0] > 0))
            return 0;
        double new_lam = th[1] / th[0];
        int done = fabs(new_lam - lam) < 1e-7 * fabs(lam);
        lam = new_lam;
        if (done)
            break;
    }
    double s = 0.0;
    for (idx k = 0; k < pb->n; k++) {
        const double *r = zw + 4 * k;
        double x0 = r[0] + r[2] * f0, x1 = r[1] + r[2] * dt0;
        double e = r[3] - (x0 * th[0] + x1 * th[1]);
        s += e * e;
    }
    memcpy(out->theta, th, sizeof th);
    memcpy(out->cov, cov, sizeof cov);
    out->ssr = s;
    out->m_last = f0;
    out->m_t = dt0;
    return 1;
}

static int get_buffer(PyObject *obj, Py_buffer *view, const char *name, idx *len)
{
    if (PyObject_GetBuffer(obj, view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
        return 0;
    if (view->itemsize != 8 || view->format == NULL || strcmp(view->format, "d") != 0) {
        PyErr_Format(PyExc_TypeError, "%s must be a contiguous float64 array", name);
        PyBuffer_Release(view);
        return 0;
    }
    *len = view->len / 8;
    return 1;
}

PyDoc_STRVAR(fit_doc,
"fit(t_edge, window, speed, latency, x_t, x_v, x_period_s, c1, c2, c3, engage_mm,\n"
"    eta_ratio, t_half_s, t_start_s, sigma_x_mm, fine_dt_s, lr_limit, detail)\n"
"--\n\n"
"The joint fit of one start-up; see amtlog.estimate.core.constant_fit_numpy for the meaning.\n"
"Returns (ok, a, b, cov00, cov01, cov11, ssr, p, lr, t_break_s, x_break_mm, xw, yw):\n"
"ok is False when the slope a is not positive; xw (n x p) and yw are bytes of float64\n"
"with detail, else None.");

static PyObject *fit(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *o_te, *o_win, *o_y, *o_lat, *o_xt, *o_xv;
    double x_period, c1, c2, c3, engage, er, t_half, t_start, sigma_x, fdt, lr_limit;
    int detail;
    if (!PyArg_ParseTuple(args, "OOOOOOdddddddddddp", &o_te, &o_win, &o_y, &o_lat, &o_xt, &o_xv,
                          &x_period, &c1, &c2, &c3, &engage, &er, &t_half, &t_start, &sigma_x,
                          &fdt, &lr_limit, &detail))
        return NULL;
    Py_buffer b[6];
    PyObject *objs[6] = {o_te, o_win, o_y, o_lat, o_xt, o_xv};
    const char *names[6] = {"t_edge", "window", "speed", "latency", "x_t", "x_v"};
    idx lens[6];
    int got = 0;
    for (; got < 6; got++)
        if (!get_buffer(objs[got], &b[got], names[got], &lens[got]))
            break;
    PyObject *result = NULL;
    double *work = NULL;
    if (got < 6)
        goto done;
    idx n = lens[0], nx = lens[4];
    if (lens[1] != n || lens[2] != n || lens[3] != n || lens[5] != nx || n < 4 || nx < 1) {
        PyErr_SetString(PyExc_ValueError,
                        "fit: fewer than 4 readings, or arrays whose lengths do not match");
        goto done;
    }
    const double *te = b[0].buf, *win = b[1].buf, *y = b[2].buf, *lat = b[3].buf;
    const double *xt = b[4].buf, *xv = b[5].buf;

    /* the fine grid: t0 .. t1 as numpy.arange(t0, t1 + dt, dt) lays it */
    double t0 = t_half, tmax = te[0];
    for (idx k = 0; k < n; k++) {
        double w0 = te[k] - win[k];
        if (w0 < t0 || isnan(w0))
            t0 = isnan(t0) ? t0 : w0; /* a nan, as numpy's min and max keep it */
        if (te[k] > tmax || isnan(te[k]))
            tmax = isnan(tmax) ? tmax : te[k];
    }
    t0 -= 0.5;
    double t1 = tmax + fdt, stop = t1 + fdt;
    double span = ceil((stop - t0) / fdt);
    if (!(span >= 2 && span <= MAX_FINE_POINTS)) { /* nan too */
        PyErr_SetString(PyExc_ValueError, "fit: the readings span no usable fine grid");
        goto done;
    }
    idx nf = (idx)span;
    /* tf xf drive big_f big_g walk peak | t_obs drive_obs s_obs | z zw zbest zc (n x 4) */
    work = scratch_of(sizeof(double) * (size_t)(7 * nf + 3 * n + 16 * n));
    if (work == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    Problem pb;
    pb.n = n;
    pb.nf = nf;
    pb.lat = lat;
    pb.t_half = t_half;
    pb.tf = work;
    pb.xf = pb.tf + nf;
    pb.drive = pb.xf + nf;
    pb.big_f = pb.drive + nf;
    double *big_g = pb.big_f + nf;
    pb.walk = big_g + nf;
    pb.peak = pb.walk + nf;
    double *t_obs = pb.peak + nf;
    pb.drive_obs = t_obs + n;
    pb.s_obs = pb.drive_obs + n;
    pb.z = pb.s_obs + n;
    /* zw: the constrained fit's whitened data; zbest: the free fit's; zc: the accepted zw */
    double *zw = pb.z + 4 * n, *zbest = zw + 4 * n, *zc = zbest + 4 * n;
    pb.t_obs = t_obs;

    double *tf = pb.tf, *xf = pb.xf, *drive = pb.drive, *big_f = pb.big_f, *walk = pb.walk;
    double delta = (t0 + fdt) - t0;
    pb.delta = delta;
    tf[0] = t0;
    tf[1] = t0 + fdt;
    for (idx i = 2; i < nf; i++)
        tf[i] = t0 + (double)i * delta;
    /* clutch position on the grid (tf is sorted: a walking index), drive torque and slope */
    idx j = 0, j_slope = -1;
    double x_slope = 0.0; /* of the clutch stream's segment j_slope (a division per segment) */
    pb.i_moving = nf;
    for (idx i = 0; i < nf; i++) {
        double x = tf[i];
        if (pb.i_moving == nf && x >= t_start)
            pb.i_moving = i;
        double v;
        if (x < xt[0])
            v = xv[0];
        else if (x >= xt[nx - 1])
            v = xv[nx - 1];
        else {
            while (j + 1 < nx && xt[j + 1] <= x)
                j++;
            if (xt[j] == x)
                v = xv[j];
            else {
                if (j != j_slope) {
                    x_slope = (xv[j + 1] - xv[j]) / (xt[j + 1] - xt[j]);
                    j_slope = j;
                }
                v = x_slope * (x - xt[j]) + xv[j];
                if (isnan(v)) { /* numpy.interp's retry from the other end (inf samples) */
                    v = x_slope * (x - xt[j + 1]) + xv[j + 1];
                    if (isnan(v) && xv[j] == xv[j + 1])
                        v = xv[j];
                }
            }
        }
        xf[i] = v;
        double d = v - engage;
        if (d < 0.0)
            d = 0.0;
        drive[i] = er * (d * (c1 + d * (c2 + d * c3)));
    }
    /* integrals of the drive torque (F, G) and of the position noise's random walk; the
     * running values in locals (through the arrays, each step would wait on a reload) */
    double rate_prev = 0.0, f_run = 0.0, g_run = 0.0, w_run = 0.0, drive_prev = 0.0;
    for (idx i = 0; i < nf; i++) {
        double d = xf[i] - engage;
        if (d < 0.0)
            d = 0.0;
        double slope = er * (c1 + d * (2 * c2 + d * 3 * c3)) * (drive[i] > 0 ? 1.0 : 0.0);
        double ss = slope * sigma_x;
        double rate = ss * ss * x_period;
        if (i > 0) {
            double f_new = f_run + 0.5 * (drive[i] + drive_prev) * fdt;
            g_run = g_run + 0.5 * (f_new + f_run) * fdt;
            f_run = f_new;
            w_run = w_run + 0.5 * (rate + rate_prev) * fdt;
        }
        big_f[i] = f_run;
        big_g[i] = g_run;
        walk[i] = w_run;
        rate_prev = rate;
        drive_prev = drive[i];
    }
    double peak_run = -INFINITY; /* a nan never reaches a level */
    for (idx i = pb.i_moving; i < nf; i++) {
        if (drive[i] > peak_run)
            peak_run = drive[i];
        pb.peak[i] = peak_run;
    }
    /* the observations: speed = a*F_mean - b*(t - t_half) + c */
    for (idx k = 0; k < n; k++) {
        double w0 = te[k] - win[k];
        double ge = interp_grid(te[k], tf, big_g, nf, delta);
        double gs = interp_grid(w0, tf, big_g, nf, delta);
        t_obs[k] = te[k] - 0.5 * win[k];
        double *zk = pb.z + 4 * k;
        zk[0] = (ge - gs) / win[k];
        zk[1] = -(t_obs[k] - t_half);
        zk[2] = 1.0;
        zk[3] = y[k];
        pb.drive_obs[k] = interp_grid(t_obs[k], tf, drive, nf, delta);
        pb.s_obs[k] = interp_grid(t_obs[k], tf, walk, nf, delta);
    }

    /* the free fit: plain least squares (every reading alike), then one refinement of weights */
    double th0[3], cov_u[9], ssr_u, th_u[3];
    int singular = !least_squares(pb.z, n, th0, cov_u, &ssr_u);
    if (!singular) {
        whiten(&pb, th0, 0.0, zbest);
        singular = !least_squares(zbest, n, th_u, cov_u, &ssr_u);
    }
    if (singular) { /* no fit (a clutch that never moved): ok is False, as numpy says it */
        result = Py_BuildValue("(OddddddidddOO)", Py_False, NAN, NAN, NAN, NAN, NAN, NAN, 3, NAN,
                               NAN, NAN, Py_None, Py_None);
        goto done;
    }
    /* the breakaway-constrained fit, its weights refined twice */
    Constrained fc, trial;
    memset(&fc, 0, sizeof fc);
    int have_c = 0;
    if (th_u[0] > 0) {
        double lam = th_u[1] / th_u[0];
        double guess[3] = {th_u[0], th_u[1], th_u[2]};
        for (int r = 0; r < WEIGHT_REFINEMENTS; r++) {
            double tz = crossing(tf, drive, pb.peak, nf, lam, pb.i_moving);
            if (!isfinite(tz))
                break;
            whiten(&pb, guess, interp_grid(tz, tf, walk, nf, delta), zw);
            if (!constrained(&pb, zw, lam, &trial))
                break;
            fc = trial;
            have_c = 1;
            if (detail)
                memcpy(zc, zw, sizeof(double) * 4 * (size_t)n);
            guess[0] = fc.theta[0];
            guess[1] = fc.theta[1];
            lam = guess[1] / guess[0];
        }
    }
    double s2_u = ssr_u / (double)(n - 3);
    if (s2_u < 1.0)
        s2_u = 1.0;
    double lr = NAN;
    int use_c = have_c;
    if (have_c) {
        lr = (fc.ssr - ssr_u) / s2_u;
        if (lr > lr_limit)
            use_c = 0;
    }
    double a, bb, c00, c01, c11, ssr;
    int p;
    if (use_c) {
        a = fc.theta[0];
        bb = fc.theta[1];
        c00 = fc.cov[0];
        c01 = fc.cov[1];
        c11 = fc.cov[3];
        ssr = fc.ssr;
        p = 2;
    } else {
        a = th_u[0];
        bb = th_u[1];
        c00 = cov_u[0];
        c01 = cov_u[1];
        c11 = cov_u[4];
        ssr = ssr_u;
        p = 3;
    }
    int ok = a > 0;
    double t_break = NAN, x_break = NAN;
    if (ok) {
        t_break = crossing(tf, drive, pb.peak, nf, bb / a, pb.i_moving);
        if (!isfinite(t_break))
            t_break = tf[0];
        x_break = interp_grid(t_break, tf, xf, nf, delta);
    }
    PyObject *xw_b = Py_None, *yw_b = Py_None;
    Py_INCREF(Py_None);
    Py_INCREF(Py_None);
    if (detail) {
        const double *src = use_c ? zc : zbest;
        double *xw = malloc(sizeof(double) * (size_t)(n * p)), *yw = malloc(sizeof(double) * (size_t)n);
        if (xw == NULL || yw == NULL) {
            free(xw);
            free(yw);
            Py_DECREF(xw_b);
            Py_DECREF(yw_b);
            PyErr_NoMemory();
            goto done;
        }
        for (idx k = 0; k < n; k++) {
            const double *r = src + 4 * k;
            if (use_c) {
                xw[2 * k] = r[0] + r[2] * fc.m_last;
                xw[2 * k + 1] = r[1] + r[2] * fc.m_t;
            } else {
                xw[3 * k] = r[0];
                xw[3 * k + 1] = r[1];
                xw[3 * k + 2] = r[2];
            }
            yw[k] = r[3];
        }
        Py_DECREF(xw_b);
        Py_DECREF(yw_b);
        xw_b = PyBytes_FromStringAndSize((const char *)xw, (Py_ssize_t)(sizeof(double) * (size_t)(n * p)));
        yw_b = PyBytes_FromStringAndSize((const char *)yw, (Py_ssize_t)(sizeof(double) * (size_t)n));
        free(xw);
        free(yw);
        if (xw_b == NULL || yw_b == NULL) {
            Py_XDECREF(xw_b);
            Py_XDECREF(yw_b);
            goto done;
        }
    }
    result = Py_BuildValue("(OddddddidddNN)", ok ? Py_True : Py_False, a, bb, c00, c01, c11, ssr,
                           p, lr, t_break, x_break, xw_b, yw_b);

done:
    scratch_trim();
    for (int i = 0; i < got; i++)
        PyBuffer_Release(&b[i]);
    return result;
}


/* --- tone-wheel readings (readings.output_speed_readings_numpy) ----------------------------- */

typedef struct {
    double row[6];
    double key; /* t_mid: the order of the table */
} Reading;

/* the readings of one wheel that updated in (t_lo, t_hi], appended at out[*n] */
static void wheel_readings(const double *t, const double *v, idx m, double period, double teeth,
                           double scale, double rpm_per_rad_s, double t_lo, double t_hi,
                           double code, Reading *out, idx *n)
{
    for (idx k = 0; k < m; k++) {
        if (k > 0 && !(v[k] != v[k - 1]))
            continue; /* not an update */
        if (!(t[k] > t_lo && t[k] <= t_hi && v[k] > 0))
            continue;
        double w = v[k] / rpm_per_rad_s;
        double tau = 2.0 * M_PI / (teeth * w);
        double spread = (isnan(tau) || isnan(period)) ? NAN : (tau < period ? tau : period);
        Reading *r = out + (*n)++;
        r->row[0] = t[k];
        r->row[1] = t[k] - 0.5 * spread;
        r->row[2] = tau;
        r->row[3] = w / scale;
        r->row[4] = spread;
        r->row[5] = code;
        r->key = r->row[1] - 0.5 * r->row[2];
    }
}

/* stable merge sort by key (numpy's argsort(kind="stable") order; nan last) */
static int before(const Reading *a, const Reading *b)
{
    if (isnan(b->key))
        return !isnan(a->key);
    return a->key < b->key;
}

static void merge_sort(Reading *a, Reading *tmp, idx n)
{
    if (n < 2)
        return;
    idx h = n / 2;
    merge_sort(a, tmp, h);
    merge_sort(a + h, tmp, n - h);
    if (!before(a + h, a + h - 1))
        return; /* already in order: the usual case */
    idx i = 0, j = h, k = 0;
    while (i < h && j < n)
        tmp[k++] = before(a + j, a + i) ? a[j++] : a[i++];
    while (i < h)
        tmp[k++] = a[i++];
    while (j < n)
        tmp[k++] = a[j++];
    memcpy(a, tmp, sizeof(Reading) * (size_t)n);
}

PyDoc_STRVAR(readings_doc,
"readings(out_t, out_v, out_period_s, out_teeth, in_t, in_v, in_period_s, in_teeth, ratio,\n"
"         rpm_per_rad_s, t_lo_s, t_hi_s)\n"
"--\n\n"
"Both tone wheels' readings in (t_lo, t_hi]: the bytes of a (6, n) float64 table, the columns\n"
"in time order (see amtlog.estimate.Readings).  in_t and in_v may be None (no input wheel).");

static PyObject *readings(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *o[4];
    double out_period, out_teeth, in_period, in_teeth, ratio, rpm_per, t_lo, t_hi;
    if (!PyArg_ParseTuple(args, "OOddOOdddddd", &o[0], &o[1], &out_period, &out_teeth, &o[2],
                          &o[3], &in_period, &in_teeth, &ratio, &rpm_per, &t_lo, &t_hi))
        return NULL;
    int wheels = o[2] == Py_None ? 1 : 2;
    Py_buffer b[4];
    const char *names[4] = {"out_t", "out_v", "in_t", "in_v"};
    idx lens[4];
    int got = 0;
    for (; got < 2 * wheels; got++)
        if (!get_buffer(o[got], &b[got], names[got], &lens[got]))
            break;
    PyObject *result = NULL;
    Reading *rs = NULL;
    double *table = NULL;
    if (got < 2 * wheels)
        goto done;
    if (lens[0] != lens[1] || (wheels == 2 && lens[2] != lens[3])) {
        PyErr_SetString(PyExc_ValueError, "readings: array lengths do not match");
        goto done;
    }
    idx cap = lens[0] + (wheels == 2 ? lens[2] : 0);
    rs = scratch_of(sizeof(Reading) * (size_t)(2 * cap + 1) + sizeof(double) * (size_t)(6 * cap + 1));
    table = rs == NULL ? NULL : (double *)(rs + 2 * cap + 1);
    if (rs == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    idx n = 0;
    wheel_readings(b[0].buf, b[1].buf, lens[0], out_period, out_teeth, 1.0, rpm_per, t_lo, t_hi,
                   0.0, rs, &n);
    if (wheels == 2)
        wheel_readings(b[2].buf, b[3].buf, lens[2], in_period, in_teeth, ratio, rpm_per, t_lo,
                       t_hi, 1.0, rs, &n);
    merge_sort(rs, rs + cap, n);
    for (idx k = 0; k < n; k++)
        for (int r = 0; r < 6; r++)
            table[r * n + k] = rs[k].row[r];
    result = PyBytes_FromStringAndSize((const char *)table, (Py_ssize_t)(sizeof(double) * (size_t)(6 * n)));

done:
    scratch_trim();
    for (int i = 0; i < got; i++)
        PyBuffer_Release(&b[i]);
    return result;
}

/* --- the paper's recipe (estimate.paper_estimate_py, without its history) ---------------- */

/* eq. (1): the clutch torque (N*m) at actuator position x (mm), ClutchCurve.torque_nm */
static double clutch_torque(double x, double c1, double c2, double c3, double engage)
{
    double d = x - engage;
    if (d < 0.0)
        d = 0.0;
    return d * (c1 + d * (c2 + d * c3));
}

PyDoc_STRVAR(paper_doc,
"paper(t, n_out, x, h, end, c1, c2, c3, engage_mm, eta, ratio, dt_s, load_nm)\n"
"--\n\n"
"Eqs. (2)-(9) on the aligned grid rows [h, end): returns (load_nm, inertia_kgm2, m), the\n"
"eq. (2) load, the batch least-squares inertia of the m momentum observations (nan for\n"
"fewer than four) and m.  load_nm, when not nan, replaces eq. (2) in eq. (3).");

static PyObject *paper(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *o[3];
    Py_ssize_t h, end;
    double c1, c2, c3, engage, eta, ratio, dt, load_in;
    if (!PyArg_ParseTuple(args, "OOOnndddddddd", &o[0], &o[1], &o[2], &h, &end, &c1, &c2, &c3,
                          &engage, &eta, &ratio, &dt, &load_in))
        return NULL;
    Py_buffer b[3];
    const char *names[3] = {"t", "n_out", "x"};
    idx lens[3];
    int got = 0;
    for (; got < 3; got++)
        if (!get_buffer(o[got], &b[got], names[got], &lens[got]))
            break;
    PyObject *result = NULL;
    if (got < 3)
        goto done;
    idx n = lens[0];
    /* end < h (lock-up before half-engagement) is no observation, as in numpy */
    if (lens[1] != n || lens[2] != n || h < 0 || h >= n || end > n) {
        PyErr_SetString(PyExc_ValueError, "paper: array lengths or rows do not match");
        goto done;
    }
    const double *n_out = b[1].buf, *x = b[2].buf;
    /* numpy takes the sums of the clutch torque between updates as differences of its
     * cumulative sum from row 0; here they are summed between the updates themselves */
    double tc_h = clutch_torque(x[h], c1, c2, c3, engage);
    double load = tc_h * eta * ratio;
    double m_load = isnan(load_in) ? load : load_in;
    double hm = 0.0, hh = 0.0;
    idx m = 0, k = h;
    double tc_k = tc_h, sum_between = 0.0; /* sum of tc over rows k+1 .. l-1 */
    for (idx l = h + 1; l < end; l++) {
        double tc_l = clutch_torque(x[l], c1, c2, c3, engage);
        if (n_out[l] != n_out[l - 1]) {
            double trap = 0.5 * (tc_k + tc_l) + sum_between;
            double mom = (trap * eta * ratio - m_load * (double)(l - k)) * dt;
            double dh = M_PI * (n_out[l] - n_out[k]) / 30.0;
            hm += dh * mom;
            hh += dh * dh;
            m++;
            k = l;
            tc_k = tc_l;
            sum_between = 0.0;
        } else {
            sum_between += tc_l;
        }
    }
    double j = m < 4 ? NAN : hm / hh;
    result = Py_BuildValue("(ddn)", load, j, (Py_ssize_t)m);

done:
    for (int i = 0; i < got; i++)
        PyBuffer_Release(&b[i]);
    return result;
}

static PyMethodDef methods[] = {
    {"fit", fit, METH_VARARGS, fit_doc},
    {"readings", readings, METH_VARARGS, readings_doc},
    {"paper", paper, METH_VARARGS, paper_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_jointfit",
    "The joint estimator's per-start-up fit in C (see amtlog/_jointfit.c).", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__jointfit(void)
{
    return PyModule_Create(&module);
}
