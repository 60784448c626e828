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

/* One scratch area per thread, kept between calls and grown as needed: a start-up's fit needs
 * a few hundred kB, which malloc would map and unmap (and the kernel zero) on every call.  The
 * fits release the GIL while they compute (amtlog.pipeline estimates a recording's start-ups on
 * several threads), so each thread has its own; a thread that is done with the fits gives its
 * area back by release_scratch() (C11's _Thread_local: no destructor runs at a thread's end). */
static _Thread_local void *scratch = NULL;
static _Thread_local size_t scratch_bytes = 0;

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

/* inverse of a p x p matrix (p <= 4) by Gauss-Jordan with partial pivoting; 0 if singular */
static int invert(const double *a, double *inv, int p)
{
    double m[4][8];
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

/* normal equations of z = [X | y] (n x (p+1), row-major, p <= 4): gram = X^T X (p x p),
 * cross = X^T y.  The sums are in locals (through the output pointers each would be stored and
 * reloaded every row); the constant load's p = 3 is spelled out, as it runs most. */
static void normal_equations(const double *z, idx n, int p, double *gram, double *cross)
{
    double g[4][4] = {{0.0}}, c[4] = {0.0};
    if (p == 3) {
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
        g[0][0] = g00, g[0][1] = g01, g[0][2] = g02, g[1][1] = g11, g[1][2] = g12, g[2][2] = g22;
        c[0] = c0, c[1] = c1, c[2] = c2;
    } else {
        int s = p + 1;
        for (idx k = 0; k < n; k++) {
            const double *r = z + s * k;
            for (int i = 0; i < p; i++) {
                for (int j = i; j < p; j++)
                    g[i][j] += r[i] * r[j];
                c[i] += r[i] * r[p];
            }
        }
    }
    for (int i = 0; i < p; i++) {
        for (int j = 0; j < p; j++)
            gram[i * p + j] = i <= j ? g[i][j] : g[j][i];
        cross[i] = c[i];
    }
}

/* out = m x for a p x p matrix m (row-major) */
static void mat_vec(const double *m, const double *x, int p, double *out)
{
    for (int i = 0; i < p; i++) {
        double t = m[p * i] * x[0];
        for (int j = 1; j < p; j++)
            t += m[p * i + j] * x[j];
        out[i] = t;
    }
}

/* least squares of z = [X | y]: theta, cov = (X^T X)^-1 and the sum of squared residuals */
static int least_squares(const double *z, idx n, int p, double *theta, double *cov, double *ssr)
{
    double gram[16], cross[4];
    normal_equations(z, n, p, gram, cross);
    if (!invert(gram, cov, p))
        return 0;
    mat_vec(cov, cross, p, theta);
    int s = p + 1;
    double sum = 0.0;
    for (idx k = 0; k < n; k++) {
        const double *r = z + s * k;
        double dot = r[0] * theta[0];
        for (int j = 1; j < p; j++)
            dot += r[j] * theta[j];
        double e = r[p] - dot;
        sum += e * e;
    }
    *ssr = sum;
    return 1;
}

/* exp(-(u*u)), the Stribeck load's fading: 0 where it underflows (beyond 2^-1075 it rounds to
 * 0 in any correct exp; libm's exp takes a slow path, with errno, for every such point) */
static double fading(double u)
{
    double x = u * u;
    return x > 745.2 ? 0.0 : exp(-x);
}

/* One start-up's data on the fine grid for one clutch lag: loadmodel.Problem */
typedef struct {
    idx n, nf, i_moving;
    int p;              /* the free form's parameters: 3, or 4 with the viscous or Stribeck term */
    int stribeck;       /* the fourth column is the Stribeck one (-G's mean), not the angle's */
    double ws;          /* the Stribeck speed w_s (rad/s) */
    const double *lat, *speed;
    double *g_obs;      /* exp(-(w/w_s)^2) at the readings (Stribeck) */
    double *big_gs;     /* G, the running integral of exp(-(w/w_s)^2) on the grid (Stribeck) */
    double *big_th2;    /* the fourth column's double integral on the grid (viscous, Stribeck) */
    double t_half;
    double *z;          /* n x (p+1): [f_mean, -(t_obs - t_half), 1, (-theta_mean), speed] */
    double *drive_obs, *s_obs;
    double *tf, *xf, *drive, *big_f, *walk, *peak;
    double delta; /* the grid's step as numpy.arange takes it */
} Problem;

/* What a fit of one start-up takes (loadmodel.Slip, and the clutch lag) */
typedef struct {
    Py_buffer b[6];
    int got;
    const double *te, *win, *y, *lat, *xt, *xv;
    idx n, nx;
    double x_period, c1, c2, c3, engage, gain, t_half, t_start, sigma_x, fdt, lag;
} Inputs;

/* the six arrays of a fit; 0 with an exception set when one is not a float64 array or the
 * lengths do not match.  release_inputs() after, either way. */
static int take_inputs(Inputs *in, PyObject *const objs[6], const char *who)
{
    static const char *names[6] = {"t_edge", "window", "speed", "latency", "x_t", "x_v"};
    idx lens[6];
    for (in->got = 0; in->got < 6; in->got++)
        if (!get_buffer(objs[in->got], &in->b[in->got], names[in->got], &lens[in->got]))
            return 0;
    idx n = lens[0], nx = lens[4];
    if (lens[1] != n || lens[2] != n || lens[3] != n || lens[5] != nx || n < 4 || nx < 1) {
        PyErr_Format(PyExc_ValueError,
                     "%s: fewer than 4 readings, or arrays whose lengths do not match", who);
        return 0;
    }
    in->n = n;
    in->nx = nx;
    in->te = in->b[0].buf;
    in->win = in->b[1].buf;
    in->y = in->b[2].buf;
    in->lat = in->b[3].buf;
    in->xt = in->b[4].buf;
    in->xv = in->b[5].buf;
    return 1;
}

static void release_inputs(Inputs *in)
{
    for (int i = 0; i < in->got; i++)
        PyBuffer_Release(&in->b[i]);
    in->got = 0;
}

/* numpy.interp(x, xp - shift, fp, left=left) for a sorted x (a walking index; x = the grid) */
static void interp_sorted(const double *x, idx nx, const double *xp, const double *fp, idx np_,
                          double shift, double left, double *out)
{
    idx j = 0, j_slope = -1;
    double slope = 0.0; /* of segment j_slope (a division per segment, not per point) */
    double first = xp[0] - shift, last = xp[np_ - 1] - shift;
    for (idx i = 0; i < nx; i++) {
        double xi = x[i], v;
        if (xi < first)
            v = left;
        else if (xi >= last)
            v = fp[np_ - 1];
        else {
            while (j + 1 < np_ && xp[j + 1] - shift <= xi)
                j++;
            double x0 = xp[j] - shift;
            if (x0 == xi)
                v = fp[j];
            else {
                double x1 = xp[j + 1] - shift;
                if (j != j_slope) {
                    slope = (fp[j + 1] - fp[j]) / (x1 - x0);
                    j_slope = j;
                }
                v = slope * (xi - x0) + fp[j];
                if (isnan(v)) { /* numpy.interp's retry from the other end (inf samples) */
                    v = slope * (xi - x1) + fp[j + 1];
                    if (isnan(v) && fp[j] == fp[j + 1])
                        v = fp[j];
                }
            }
        }
        out[i] = v;
    }
}

/* the mean over each reading's tooth period of a quantity whose double integral on the grid is
 * g2: (G(t_edge) - G(t_edge - window)) / window */
static double period_mean(const Problem *pb, const double *g2, double te, double win)
{
    double ge = interp_grid(te, pb->tf, g2, pb->nf, pb->delta);
    double gs = interp_grid(te - win, pb->tf, g2, pb->nf, pb->delta);
    return (ge - gs) / win;
}

/* The fourth column's grid: from the measured speed on the grid ``sf`` (which may be
 * pb->big_th2 itself, overwritten as it goes), the output's angle's double integral (viscous)
 * or, at the Stribeck speed ws, G and GG of g = exp(-(w/w_s)^2) and g at the readings */
static void fourth_column(Problem *pb, const Inputs *in, const double *sf, double ws)
{
    int stribeck = pb->stribeck;
    double th_run = 0.0, th2_run = 0.0, wf_prev = 0.0, fdt = in->fdt;
    for (idx i = 0; i < pb->nf; i++) {
        double wf = sf[i];
        if (stribeck) {
            wf = fading(wf / ws);
        }
        if (i > 0) {
            double th_new = th_run + 0.5 * (wf + wf_prev) * fdt;
            th2_run = th2_run + 0.5 * (th_new + th_run) * fdt;
            th_run = th_new;
        }
        if (stribeck)
            pb->big_gs[i] = th_run;
        pb->big_th2[i] = th2_run;
        wf_prev = wf;
    }
    if (stribeck)
        for (idx k = 0; k < pb->n; k++) {
            pb->g_obs[k] = fading(in->y[k] / ws);
        }
}

/* the Problem of lay_problem at another Stribeck speed ws: its Stribeck column anew, from the
 * measured speed on the grid ``sf`` (the rest does not depend on ws) */
static void relay_stribeck(Problem *pb, const Inputs *in, const double *sf, double ws)
{
    pb->ws = ws;
    fourth_column(pb, in, sf, ws);
    for (idx k = 0; k < pb->n; k++)
        pb->z[5 * k + 3] = -period_mean(pb, pb->big_th2, in->te[k], in->win[k]);
}

/* Problem's constructor: the fine grid, the drive torque, its integrals and the position
 * noise's random walk on it, and the observations' regressors; viscous adds the output's angle
 * column, a Stribeck speed ws > 0 (instead) the Stribeck column (stribeck.Columns).  ``extra``
 * doubles of scratch are kept after the problem's arrays, at *extra_at.  LAID, or (no Python
 * API is called: it runs without the GIL) NO_GRID when the readings span no usable grid and
 * NO_MEMORY when memory is short: laid_or_raise() sets the exception. */
enum { LAID = 1, NO_GRID = 0, NO_MEMORY = -1 };

static int laid_or_raise(int status)
{
    if (status == NO_GRID)
        PyErr_SetString(PyExc_ValueError, "fit: the readings span no usable fine grid");
    else if (status == NO_MEMORY)
        PyErr_NoMemory();
    return status == LAID;
}

static int lay_problem(Problem *pb, const Inputs *in, int viscous, double ws, size_t extra,
                       double **extra_at)
{
    int stribeck = ws > 0.0;
    idx n = in->n;
    const double *te = in->te, *win = in->win;
    double fdt = in->fdt;
    /* the fine grid: t0 .. t1 as numpy.arange(t0, t1 + dt, dt) lays it */
    double t0 = in->t_half, tmax = te[0];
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
    if (!(span >= 2 && span <= MAX_FINE_POINTS)) /* nan too */
        return NO_GRID;
    idx nf = (idx)span;
    int fourth = viscous || stribeck, p = fourth ? 4 : 3;
    /* tf xf drive big_f big_g walk peak [big_th2 [big_gs]] | drive_obs s_obs [g_obs] |
     * z (n x (p+1)) | extra */
    size_t grids = 7 + (size_t)fourth + (size_t)stribeck, obs = 2 + (size_t)stribeck;
    double *work = scratch_of(sizeof(double) * (grids * (size_t)nf + (obs + (size_t)p + 1) *
                                                (size_t)n) + sizeof(double) * extra);
    if (work == NULL)
        return NO_MEMORY;
    pb->n = n;
    pb->nf = nf;
    pb->p = p;
    pb->stribeck = stribeck;
    pb->ws = ws;
    pb->lat = in->lat;
    pb->speed = in->y;
    pb->t_half = in->t_half;
    pb->tf = work;
    pb->xf = pb->tf + nf;
    pb->drive = pb->xf + nf;
    pb->big_f = pb->drive + nf;
    double *big_g = pb->big_f + nf;
    pb->walk = big_g + nf;
    pb->peak = pb->walk + nf;
    double *big_th2 = fourth ? pb->peak + nf : NULL;
    pb->big_th2 = big_th2;
    pb->big_gs = stribeck ? big_th2 + nf : NULL;
    pb->drive_obs = pb->peak + (grids - 6) * (size_t)nf;
    pb->s_obs = pb->drive_obs + n;
    pb->g_obs = stribeck ? pb->s_obs + n : NULL;
    pb->z = pb->s_obs + (obs - 1) * (size_t)n;
    *extra_at = pb->z + (p + 1) * n;

    double *tf = pb->tf, *xf = pb->xf, *drive = pb->drive, *big_f = pb->big_f, *walk = pb->walk;
    double delta = (t0 + fdt) - t0;
    pb->delta = delta;
    tf[0] = t0;
    tf[1] = t0 + fdt;
    for (idx i = 2; i < nf; i++)
        tf[i] = t0 + (double)i * delta;
    pb->i_moving = nf;
    for (idx i = 0; i < nf; i++)
        if (tf[i] >= in->t_start) {
            pb->i_moving = i;
            break;
        }
    /* the clutch position on the grid (its clock ``lag`` behind), the drive torque */
    interp_sorted(tf, nf, in->xt, in->xv, in->nx, in->lag, in->xv[0], xf);
    double er = in->gain, c1 = in->c1, c2 = in->c2, c3 = in->c3, engage = in->engage;
    for (idx i = 0; i < nf; i++) {
        double d = xf[i] - engage;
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
        double ss = slope * in->sigma_x;
        double rate = ss * ss * in->x_period;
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
    for (idx i = pb->i_moving; i < nf; i++) {
        if (drive[i] > peak_run)
            peak_run = drive[i];
        pb->peak[i] = peak_run;
    }
    if (fourth) {
        /* the output's angle (rad) from the measured speed, 0 before the first reading, or
         * (Stribeck) the integrals G and GG of g = exp(-(w/w_s)^2), g = 1 at rest; the speed
         * on the grid goes through big_th2, overwritten by the double integral as it goes */
        double *t_obs = pb->drive_obs; /* for now: the readings' mid instants */
        for (idx k = 0; k < n; k++)
            t_obs[k] = te[k] - 0.5 * win[k];
        interp_sorted(tf, nf, t_obs, in->y, n, 0.0, 0.0, big_th2);
        fourth_column(pb, in, big_th2, ws);
    }
    /* the observations: speed = a*F_mean - b*(t - t_half) + c [- d*Theta_mean] */
    int s = p + 1;
    for (idx k = 0; k < n; k++) {
        double t_obs = te[k] - 0.5 * win[k];
        double *zk = pb->z + s * k;
        zk[0] = period_mean(pb, big_g, te[k], win[k]);
        zk[1] = -(t_obs - in->t_half);
        zk[2] = 1.0;
        if (fourth)
            zk[3] = -period_mean(pb, big_th2, te[k], win[k]);
        zk[p] = in->y[k];
        pb->drive_obs[k] = interp_grid(t_obs, tf, drive, nf, delta);
        pb->s_obs[k] = interp_grid(t_obs, tf, walk, nf, delta);
    }
    return LAID;
}

#define MAX_WHITENED 16 /* columns whiten_columns takes */

/* rls.whiten_random_walk of the n x s array z with the weights loadmodel.Problem.whiten gives
 * for theta = (a, b, c[, d]) of the free form (d only where the design has the viscous column;
 * e, the Stribeck excess, as stribeck._whiten gives them, where it has the Stribeck one) */
static void whiten_columns(const Problem *pb, const double *theta, double walk0, const double *z,
                           int s, double *out)
{
    idx n = pb->n;
    int fourth = pb->p == 4;
    const double *w4 = pb->stribeck ? pb->g_obs : pb->speed; /* what the fourth term takes */
    double p_post = 0.0, wk_prev = 0.0;
    double mean[MAX_WHITENED] = {0.0};
    for (idx k = 0; k < n; k++) {
        double acc = theta[0] * pb->drive_obs[k] - theta[1];
        if (fourth)
            acc = acc - theta[3] * w4[k];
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
        const double *zk = z + s * k;
        double *ok = out + s * k;
        for (int c = 0; c < s; c++) {
            ok[c] = (zk[c] - mean[c]) / sv;
            mean[c] = (1.0 - gain) * mean[c] + gain * zk[c];
        }
    }
}

/* whiten_columns of the problem's own [X | y] */
static void whiten(const Problem *pb, const double *theta, double walk0, double *out)
{
    whiten_columns(pb, theta, walk0, pb->z, pb->p + 1, out);
}

/* the breakaway-constrained fit: free = M constrained, M the identity on a, b (and d) with the
 * intercept's row c = f0 a + dt0 b, f0 = -F(t0), dt0 = t0 - t_half (loadmodel._constraint_map);
 * the Stribeck load's (a, b, e) has c = f0 a + dt0 b + g0 e, g0 = G(t0) (stribeck.fit_at) */
typedef struct {
    int pc;                     /* 2, or 3 with the viscous or Stribeck term (a, b, d) */
    double theta[3], cov[9], ssr;
    double row2[3];             /* row 3 of M: f0, dt0, g0 (0 but for the Stribeck load) */
} Constrained;

/* the free parameter each constrained one is (a, b, d) */
static const int FREE_OF[3] = {0, 1, 3};

/* column j of X M for the row r of a whitened [X | y] */
static double constrained_column(const double *r, int j, const double row2[3])
{
    return r[FREE_OF[j]] + r[2] * row2[j];
}

/* the breakaway-constrained fit on whitened z, the breakaway instant iterated to its fixed
 * point from the load lam (loadmodel.Problem.constrained_from, one round); *lam is left at the
 * last load.  0 where there is none (no crossing, singular, a <= 0). */
static int constrained(const Problem *pb, const double *zw, double *lam, Constrained *out)
{
    int p = pb->p, pc = p - 1;
    double gram[16], cross[4];
    normal_equations(zw, pb->n, p, gram, cross);
    double th[3] = {NAN, NAN, NAN}, cov[9], row2[3] = {NAN, NAN, 0.0};
    for (int i = 0; i < 9; i++)
        cov[i] = NAN;
    for (int it = 0; it < CONSTRAINT_ITERATIONS; it++) {
        double tz = crossing(pb->tf, pb->drive, pb->peak, pb->nf, *lam, pb->i_moving);
        if (!isfinite(tz))
            return 0;
        row2[0] = -interp_grid(tz, pb->tf, pb->big_f, pb->nf, pb->delta);
        row2[1] = tz - pb->t_half;
        if (pb->stribeck)
            row2[2] = interp_grid(tz, pb->tf, pb->big_gs, pb->nf, pb->delta);
        /* A = M^T gram M, c = M^T cross */
        double gm[4][3], a[9], c[3];
        for (int i = 0; i < p; i++)
            for (int j = 0; j < pc; j++)
                gm[i][j] = gram[p * i + FREE_OF[j]] + gram[p * i + 2] * row2[j];
        for (int i = 0; i < pc; i++) {
            for (int j = 0; j < pc; j++)
                a[pc * i + j] = gm[FREE_OF[i]][j] + row2[i] * gm[2][j];
            c[i] = cross[FREE_OF[i]] + row2[i] * cross[2];
        }
        if (!invert(a, cov, pc))
            return 0;
        mat_vec(cov, c, pc, th);
        if (!(th[0] > 0))
            return 0;
        /* the load at rest: T0 = b/a, or T0 + dT = (b + e)/a */
        double new_lam = pb->stribeck ? (th[1] + th[2]) / th[0] : th[1] / th[0];
        int done = fabs(new_lam - *lam) < 1e-7 * fabs(*lam);
        *lam = new_lam;
        if (done)
            break;
    }
    int s = p + 1;
    double sum = 0.0;
    for (idx k = 0; k < pb->n; k++) {
        const double *r = zw + s * k;
        double dot = constrained_column(r, 0, row2) * th[0];
        for (int j = 1; j < pc; j++)
            dot += constrained_column(r, j, row2) * th[j];
        double e = r[p] - dot;
        sum += e * e;
    }
    out->pc = pc;
    memcpy(out->theta, th, sizeof th);
    memcpy(out->cov, cov, sizeof cov);
    out->ssr = sum;
    memcpy(out->row2, row2, sizeof row2);
    return 1;
}

/* the free form's (a, b, c[, d]) of a constrained fit (_full(M @ theta)) */
static void constrained_free(const Constrained *fc, double full[4])
{
    full[0] = fc->theta[0];
    full[1] = fc->theta[1];
    full[2] = fc->row2[0] * fc->theta[0] + fc->row2[1] * fc->theta[1];
    if (fc->row2[2] != 0.0) /* the Stribeck load's e G(t0) */
        full[2] = full[2] + fc->row2[2] * fc->theta[2];
    full[3] = fc->pc == 3 ? fc->theta[2] : 0.0;
}

/* a constrained fit's whitened regressors (n x pc) and residuals from the whitened [X | y] */
static void constrained_detail(const Problem *pb, const double *zw, const Constrained *fc,
                               double *xw, double *e)
{
    int s = pb->p + 1, pc = fc->pc;
    for (idx k = 0; k < pb->n; k++) {
        const double *r = zw + s * k;
        double dot = 0.0;
        for (int j = 0; j < pc; j++) {
            double x = constrained_column(r, j, fc->row2);
            xw[pc * k + j] = x;
            dot = j == 0 ? x * fc->theta[0] : dot + x * fc->theta[j];
        }
        e[k] = r[pb->p] - dot;
    }
}

/* the breakaway instant and clutch position of a fit whose load at rest is ``level``
 * (loadmodel._breakaway: b/a) */
static void breakaway(const Problem *pb, double level, double *t_break, double *x_break)
{
    double t = crossing(pb->tf, pb->drive, pb->peak, pb->nf, level, pb->i_moving);
    if (!isfinite(t))
        t = pb->tf[0];
    *t_break = t;
    *x_break = interp_grid(t, pb->tf, pb->xf, pb->nf, pb->delta);
}

static PyObject *bytes_of(const double *a, idx count)
{
    return PyBytes_FromStringAndSize((const char *)a, (Py_ssize_t)(sizeof(double) * (size_t)count));
}

PyDoc_STRVAR(fit_doc,
"fit(t_edge, window, speed, latency, x_t, x_v, x_period_s, c1, c2, c3, engage_mm,\n"
"    eta_ratio, t_half_s, t_start_s, sigma_x_mm, fine_dt_s, lr_limit, detail)\n"
"--\n\n"
"The joint fit of one start-up; see amtlog.estimate.core.constant_fit_numpy for the meaning.\n"
"Returns (ok, a, b, cov00, cov01, cov11, ssr, p, lr, t_break_s, x_break_mm, xw, yw):\n"
"ok is False when the slope a is not positive; xw (n x p) and yw are bytes of float64\n"
"with detail, else None.");

/* What fit() computes, without the GIL: the constant-load fit of constant_fit_numpy */
typedef struct {
    int laid;    /* lay_problem's status */
    int singular; /* no free fit: ok is False, every number nan */
    int ok, p;
    double a, bb, c00, c01, c11, ssr, lr, t_break, x_break;
    const double *xw, *yw; /* with detail: in the scratch, n x p and n */
} ConstantFit;

static void fit_core(Inputs *in, double lr_limit, int detail, ConstantFit *out)
{
    Problem pb;
    double *zw;
    out->laid = lay_problem(&pb, in, 0, 0.0, (size_t)(16 * in->n), &zw);
    if (out->laid != LAID)
        return;
    idx n = in->n;
    /* zw: the constrained fit's whitened data; zbest: the free fit's; zc: the accepted zw;
     * after them the detail's regressors and readings */
    double *zbest = zw + 4 * n, *zc = zbest + 4 * n;

    /* the free fit: plain least squares (every reading alike), then one refinement of weights */
    double th0[4] = {0.0, 0.0, 0.0, 0.0}, cov_u[9], ssr_u, th_u[3];
    int singular = !least_squares(pb.z, n, 3, th0, cov_u, &ssr_u);
    if (!singular) {
        whiten(&pb, th0, 0.0, zbest);
        singular = !least_squares(zbest, n, 3, th_u, cov_u, &ssr_u);
    }
    out->singular = singular;
    if (singular) /* no fit (a clutch that never moved): ok is False, as numpy says it */
        return;
    /* the breakaway-constrained fit, its weights refined twice */
    Constrained fc, trial;
    memset(&fc, 0, sizeof fc);
    int have_c = 0;
    if (th_u[0] > 0) {
        double lam = th_u[1] / th_u[0];
        double guess[4] = {th_u[0], th_u[1], th_u[2], 0.0};
        for (int r = 0; r < WEIGHT_REFINEMENTS; r++) {
            double tz = crossing(pb.tf, pb.drive, pb.peak, pb.nf, lam, pb.i_moving);
            if (!isfinite(tz))
                break;
            whiten(&pb, guess, interp_grid(tz, pb.tf, pb.walk, pb.nf, pb.delta), zw);
            if (!constrained(&pb, zw, &lam, &trial))
                break;
            fc = trial;
            have_c = 1;
            if (detail)
                memcpy(zc, zw, sizeof(double) * 4 * (size_t)n);
            guess[0] = fc.theta[0];
            guess[1] = fc.theta[1];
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
    out->lr = lr;
    if (use_c) {
        out->a = fc.theta[0];
        out->bb = fc.theta[1];
        out->c00 = fc.cov[0];
        out->c01 = fc.cov[1];
        out->c11 = fc.cov[3];
        out->ssr = fc.ssr;
        out->p = 2;
    } else {
        out->a = th_u[0];
        out->bb = th_u[1];
        out->c00 = cov_u[0];
        out->c01 = cov_u[1];
        out->c11 = cov_u[4];
        out->ssr = ssr_u;
        out->p = 3;
    }
    int p = out->p;
    out->ok = out->a > 0;
    out->t_break = out->x_break = NAN;
    if (out->ok)
        breakaway(&pb, out->bb / out->a, &out->t_break, &out->x_break);
    out->xw = out->yw = NULL;
    if (detail) {
        /* in the scratch after zc: the regressors (n x p) and the readings */
        double *xw = zc + 4 * n, *yw = xw + 3 * n;
        for (idx k = 0; k < n; k++) {
            const double *r = (use_c ? zc : zbest) + 4 * k;
            for (int j = 0; j < p; j++)
                xw[p * k + j] = use_c ? constrained_column(r, j, fc.row2) : r[j];
            yw[k] = r[3];
        }
        out->xw = xw;
        out->yw = yw;
    }
}

static PyObject *fit(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *objs[6];
    Inputs in;
    double lr_limit;
    int detail;
    in.got = 0;
    in.lag = 0.0;
    if (!PyArg_ParseTuple(args, "OOOOOOdddddddddddp", &objs[0], &objs[1], &objs[2], &objs[3],
                          &objs[4], &objs[5], &in.x_period, &in.c1, &in.c2, &in.c3, &in.engage,
                          &in.gain, &in.t_half, &in.t_start, &in.sigma_x, &in.fdt, &lr_limit,
                          &detail))
        return NULL;
    PyObject *result = NULL;
    ConstantFit f;
    if (!take_inputs(&in, objs, "fit"))
        goto done;
    Py_BEGIN_ALLOW_THREADS
    fit_core(&in, lr_limit, detail, &f);
    Py_END_ALLOW_THREADS
    if (!laid_or_raise(f.laid))
        goto done;
    if (f.singular) {
        result = Py_BuildValue("(OddddddidddOO)", Py_False, NAN, NAN, NAN, NAN, NAN, NAN, 3, NAN,
                               NAN, NAN, Py_None, Py_None);
        goto done;
    }
    PyObject *xw_b = Py_None, *yw_b = Py_None;
    Py_INCREF(Py_None);
    Py_INCREF(Py_None);
    if (detail) {
        Py_DECREF(xw_b);
        Py_DECREF(yw_b);
        xw_b = bytes_of(f.xw, in.n * f.p);
        yw_b = bytes_of(f.yw, in.n);
        if (xw_b == NULL || yw_b == NULL) {
            Py_XDECREF(xw_b);
            Py_XDECREF(yw_b);
            goto done;
        }
    }
    result = Py_BuildValue("(OddddddidddNN)", f.ok ? Py_True : Py_False, f.a, f.bb, f.c00, f.c01,
                           f.c11, f.ssr, f.p, f.lr, f.t_break, f.x_break, xw_b, yw_b);

done:
    scratch_trim();
    release_inputs(&in);
    return result;
}

PyDoc_STRVAR(model_fit_doc,
"model_fit(t_edge, window, speed, latency, x_t, x_v, x_period_s, c1, c2, c3, engage_mm,\n"
"          gain, t_ref_s, t_start_s, sigma_x_mm, fine_dt_s, lag_s, viscous, constrained,\n"
"          refine, rounds)\n"
"--\n\n"
"One load model's fit of one start-up at one clutch lag: loadmodel.Problem(slip, lag_s)\n"
".fit_numpy(viscous, constrained, refine), with ``rounds`` rounds of the constrained fit.\n"
"Returns None where there is no fit, else (a, b, c, d, cov, ssr, residuals, design,\n"
"t_break_s, x_break_mm): (a, b, c, d) of the free form (d = 0 for the constant load), and\n"
"the bytes of float64 arrays cov (p x p), residuals (n) and design (n x p), whitened, p the\n"
"parameters fitted: 3 (free) or 2 (constrained), one more with the viscous term.");

/* What load_fit computes, without the GIL */
typedef struct {
    int laid;          /* lay_problem's status */
    int have;          /* a fit (else None) */
    int pf;            /* the parameters of the fit returned */
    double full[4], ssr, t_break, x_break;
    const double *cov, *e, *xw; /* in the scratch: pf x pf, n, n x pf */
} LoadFit;

static void fit_laid(Problem *pbp, double *zw, int want_constrained, int refine, int rounds,
                     LoadFit *out);

static void load_fit_core(Inputs *in, int viscous, int want_constrained, int refine, int rounds,
                          double ws, LoadFit *out)
{
    Problem pb;
    double *zw;
    idx n = in->n;
    out->have = 0;
    /* zw | cov (16) | residuals (n) | design (n x 4) */
    out->laid = lay_problem(&pb, in, viscous, ws, (size_t)(10 * n + 16), &zw);
    if (out->laid != LAID)
        return;
    fit_laid(&pb, zw, want_constrained, refine, rounds, out);
}

/* load_fit_core's fit of a laid problem, zw its scratch (10 n + 16 doubles) */
static void fit_laid(Problem *pbp, double *zw, int want_constrained, int refine, int rounds,
                     LoadFit *out)
{
    Problem pb = *pbp;
    idx n = pb.n;
    double ws = pb.stribeck ? pb.ws : 0.0;
    out->have = 0;
    int p = pb.p, s = p + 1;
    double *cov = zw + s * n, *e = cov + 16, *xw = e + n;

    /* the free fit: unweighted least squares, then the weights refined ``refine`` times */
    double th[4] = {0.0, 0.0, 0.0, 0.0}, ssr;
    int ok = least_squares(pb.z, n, p, th, cov, &ssr);
    for (int r = 0; ok && r < refine; r++) {
        whiten(&pb, th, 0.0, zw);
        ok = least_squares(zw, n, p, th, cov, &ssr);
    }
    if (!ok || !(th[0] > 0))
        return;
    double *full = out->full;
    full[0] = th[0];
    full[1] = th[1];
    full[2] = th[2];
    full[3] = p == 4 ? th[3] : 0.0;
    int pf = p;
    if (!want_constrained) {
        for (idx k = 0; k < n; k++) {
            const double *rw = zw + s * k;
            double dot = rw[0] * th[0];
            for (int j = 1; j < p; j++)
                dot += rw[j] * th[j];
            e[k] = rw[p] - dot;
            memcpy(xw + p * k, rw, sizeof(double) * (size_t)p);
        }
    } else {
        /* Problem.constrained_from: the last round that succeeded, None when none did */
        double lam = (ws > 0.0 ? full[1] + full[3] : full[1]) / full[0];
        int have = 0;
        Constrained fc;
        for (int r = 0; r < rounds; r++) {
            double tz = crossing(pb.tf, pb.drive, pb.peak, pb.nf, lam, pb.i_moving);
            if (!isfinite(tz))
                break;
            whiten(&pb, full, interp_grid(tz, pb.tf, pb.walk, pb.nf, pb.delta), zw);
            if (!constrained(&pb, zw, &lam, &fc))
                break;
            have = 1;
            constrained_free(&fc, full);
            constrained_detail(&pb, zw, &fc, xw, e);
            pf = fc.pc;
            memcpy(cov, fc.cov, sizeof(double) * (size_t)(pf * pf));
            ssr = 0.0;
            for (idx k = 0; k < n; k++)
                ssr += e[k] * e[k];
        }
        if (!have)
            return;
    }
    breakaway(&pb, (ws > 0.0 ? full[1] + full[3] : full[1]) / full[0], &out->t_break,
              &out->x_break);
    out->have = 1;
    out->pf = pf;
    out->ssr = ssr;
    out->cov = cov;
    out->e = e;
    out->xw = xw;
}

/* a fit's tuple (model_fit's doc): its numbers from f, its arrays cov, e and xw (n readings) */
static PyObject *fit_tuple(const LoadFit *f, const double *cov, const double *e,
                           const double *xw, idx n)
{
    PyObject *result = NULL;
    int pf = f->pf;
    PyObject *cov_b = bytes_of(cov, pf * pf), *e_b = bytes_of(e, n), *xw_b = bytes_of(xw, n * pf);
    if (cov_b != NULL && e_b != NULL && xw_b != NULL)
        result = Py_BuildValue("(ddddOdOOdd)", f->full[0], f->full[1], f->full[2], f->full[3],
                               cov_b, f->ssr, e_b, xw_b, f->t_break, f->x_break);
    Py_XDECREF(cov_b);
    Py_XDECREF(e_b);
    Py_XDECREF(xw_b);
    return result;
}

/* model_fit and stribeck_fit once their arguments are parsed: the Stribeck load where ws > 0
 * (then viscous is 0 and the fit constrained) */
static PyObject *load_fit(PyObject *const objs[6], Inputs *in, int viscous, int want_constrained,
                          int refine, int rounds, double ws, const char *who)
{
    if (refine < 1) {
        PyErr_Format(PyExc_ValueError, "%s: refine must be at least 1", who);
        return NULL;
    }
    PyObject *result = NULL;
    LoadFit f;
    if (!take_inputs(in, objs, who))
        goto done;
    Py_BEGIN_ALLOW_THREADS
    load_fit_core(in, viscous, want_constrained, refine, rounds, ws, &f);
    Py_END_ALLOW_THREADS
    if (!laid_or_raise(f.laid))
        goto done;
    if (!f.have) {
        Py_INCREF(Py_None);
        result = Py_None;
        goto done;
    }
    result = fit_tuple(&f, f.cov, f.e, f.xw, in->n);

done:
    scratch_trim();
    release_inputs(in);
    return result;
}

static PyObject *model_fit(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *objs[6];
    Inputs in;
    int viscous, want_constrained, refine, rounds;
    in.got = 0;
    if (!PyArg_ParseTuple(args, "OOOOOOdddddddddddppii", &objs[0], &objs[1], &objs[2],
                          &objs[3], &objs[4], &objs[5], &in.x_period, &in.c1, &in.c2, &in.c3,
                          &in.engage, &in.gain, &in.t_half, &in.t_start, &in.sigma_x, &in.fdt,
                          &in.lag, &viscous, &want_constrained, &refine, &rounds))
        return NULL;
    return load_fit(objs, &in, viscous, want_constrained, refine, rounds, 0.0, "model_fit");
}

PyDoc_STRVAR(stribeck_fit_doc,
"stribeck_fit(t_edge, window, speed, latency, x_t, x_v, x_period_s, c1, c2, c3, engage_mm,\n"
"             gain, t_ref_s, t_start_s, sigma_x_mm, fine_dt_s, lag_s, speed_rad_s, refine,\n"
"             rounds)\n"
"--\n\n"
"The breakaway-constrained Stribeck fit of one start-up at one w_s = speed_rad_s > 0:\n"
"amtlog.estimate.stribeck.fit_at_numpy, its free fit's weights refined ``refine`` times and\n"
"``rounds`` rounds of the constrained one.  Returns what model_fit returns, (a, b, c, e)\n"
"the free form's parameters (e = dT/J) and p = 3: (a, b, e).");

static PyObject *stribeck_fit(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *objs[6];
    Inputs in;
    double ws;
    int refine, rounds;
    in.got = 0;
    if (!PyArg_ParseTuple(args, "OOOOOOddddddddddddii", &objs[0], &objs[1], &objs[2], &objs[3],
                          &objs[4], &objs[5], &in.x_period, &in.c1, &in.c2, &in.c3, &in.engage,
                          &in.gain, &in.t_half, &in.t_start, &in.sigma_x, &in.fdt, &in.lag, &ws,
                          &refine, &rounds))
        return NULL;
    if (!(ws > 0.0 && isfinite(ws))) {
        PyErr_SetString(PyExc_ValueError, "stribeck_fit: speed_rad_s must be positive");
        return NULL;
    }
    return load_fit(objs, &in, 0, 1, refine, rounds, ws, "stribeck_fit");
}


PyDoc_STRVAR(stribeck_fits_doc,
"stribeck_fits(t_edge, window, speed, latency, x_t, x_v, x_period_s, c1, c2, c3, engage_mm,\n"
"              gain, t_ref_s, t_start_s, sigma_x_mm, fine_dt_s, lag_s, speeds, refine,\n"
"              rounds)\n"
"--\n\n"
"stribeck_fit at each w_s of ``speeds`` (a float64 array, each > 0), in a list: the grid\n"
"laid once, its Stribeck column anew for each w_s; the same numbers as one call each.");

/* what stribeck_fits keeps of each w_s's fit, past the scratch the next one takes */
typedef struct {
    LoadFit f;
    double *cov, *e, *xw; /* in the results' own area */
} KeptFit;

static int stribeck_fits_core(Inputs *in, const double *speeds, idx ks, int refine, int rounds,
                              KeptFit *kept, double *area)
{
    Problem pb;
    double *zw;
    idx n = in->n;
    /* zw | cov (16) | residuals (n) | design (n x 4) | the speed on the grid (its size) */
    int laid = lay_problem(&pb, in, 0, speeds[0], (size_t)(10 * n + 16), &zw);
    if (laid != LAID)
        return laid;
    double *sf = malloc(sizeof(double) * (size_t)(pb.nf + n));
    if (sf == NULL)
        return NO_MEMORY;
    double *t_obs = sf + pb.nf;
    for (idx k = 0; k < n; k++)
        t_obs[k] = in->te[k] - 0.5 * in->win[k];
    interp_sorted(pb.tf, pb.nf, t_obs, in->y, n, 0.0, 0.0, sf);
    for (idx j = 0; j < ks; j++) {
        if (j > 0)
            relay_stribeck(&pb, in, sf, speeds[j]);
        KeptFit *kf = kept + j;
        fit_laid(&pb, zw, 1, refine, rounds, &kf->f);
        kf->f.laid = LAID;
        if (!kf->f.have)
            continue;
        int pf = kf->f.pf;
        kf->cov = area + (size_t)j * (size_t)(16 + 5 * n);
        kf->e = kf->cov + 16;
        kf->xw = kf->e + n;
        memcpy(kf->cov, kf->f.cov, sizeof(double) * (size_t)(pf * pf));
        memcpy(kf->e, kf->f.e, sizeof(double) * (size_t)n);
        memcpy(kf->xw, kf->f.xw, sizeof(double) * (size_t)(n * pf));
    }
    free(sf);
    return LAID;
}

static PyObject *stribeck_fits(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *objs[6], *speeds_obj;
    Inputs in;
    int refine, rounds;
    in.got = 0;
    if (!PyArg_ParseTuple(args, "OOOOOOdddddddddddOii", &objs[0], &objs[1], &objs[2], &objs[3],
                          &objs[4], &objs[5], &in.x_period, &in.c1, &in.c2, &in.c3, &in.engage,
                          &in.gain, &in.t_half, &in.t_start, &in.sigma_x, &in.fdt, &in.lag,
                          &speeds_obj, &refine, &rounds))
        return NULL;
    Py_buffer sp;
    idx ks;
    if (!get_buffer(speeds_obj, &sp, "speeds", &ks))
        return NULL;
    const double *speeds = sp.buf;
    PyObject *result = NULL;
    KeptFit *kept = NULL;
    double *area = NULL;
    if (refine < 1) {
        PyErr_SetString(PyExc_ValueError, "stribeck_fits: refine must be at least 1");
        goto done;
    }
    for (idx j = 0; j < ks; j++)
        if (!(speeds[j] > 0.0 && isfinite(speeds[j]))) {
            PyErr_SetString(PyExc_ValueError, "stribeck_fits: speeds must be positive");
            goto done;
        }
    if (ks == 0) {
        result = PyList_New(0);
        goto done;
    }
    if (!take_inputs(&in, objs, "stribeck_fits"))
        goto done;
    idx n = in.n;
    kept = calloc((size_t)ks, sizeof(KeptFit));
    area = malloc(sizeof(double) * (size_t)ks * (size_t)(16 + 5 * n));
    if (kept == NULL || area == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    int laid;
    Py_BEGIN_ALLOW_THREADS
    laid = stribeck_fits_core(&in, speeds, ks, refine, rounds, kept, area);
    Py_END_ALLOW_THREADS
    if (!laid_or_raise(laid))
        goto done;
    result = PyList_New(ks);
    if (result == NULL)
        goto done;
    for (idx j = 0; j < ks; j++) {
        KeptFit *kf = kept + j;
        PyObject *item;
        if (!kf->f.have) {
            Py_INCREF(Py_None);
            item = Py_None;
        } else {
            item = fit_tuple(&kf->f, kf->cov, kf->e, kf->xw, n);
            if (item == NULL) {
                Py_CLEAR(result);
                goto done;
            }
        }
        PyList_SET_ITEM(result, j, item);
    }

done:
    free(kept);
    free(area);
    PyBuffer_Release(&sp);
    scratch_trim();
    release_inputs(&in);
    return result;
}


/* --- the Stribeck score test (stribeck.score_numpy) ------------------------------------------ */

/* v minus its projection on the orthonormal columns q (m columns of n, one after the other) */
static void project_out(double *v, const double *q, int m, idx n)
{
    for (int j = 0; j < m; j++) {
        const double *qj = q + (size_t)j * (size_t)n;
        double d = 0.0;
        for (idx k = 0; k < n; k++)
            d += qj[k] * v[k];
        for (idx k = 0; k < n; k++)
            v[k] -= d * qj[k];
    }
}

/* orthonormal columns spanning the m columns of a (n each, one after the other; overwritten)
 * by Gram-Schmidt, each column's projection taken out twice ("twice is enough"); a column
 * that vanishes is dropped.  The columns kept. */
static int orthonormal(double *a, int m, idx n)
{
    int kept = 0;
    for (int j = 0; j < m; j++) {
        double *v = a + (size_t)j * (size_t)n, *dst = a + (size_t)kept * (size_t)n;
        for (int twice = 0; twice < 2; twice++)
            project_out(v, a, kept, n);
        double norm = 0.0;
        for (idx k = 0; k < n; k++)
            norm += v[k] * v[k];
        norm = sqrt(norm);
        if (!(norm > 0.0))
            continue;
        for (idx k = 0; k < n; k++)
            dst[k] = v[k] / norm;
        kept++;
    }
    return kept;
}

static double dot_of(const double *x, const double *y, idx n)
{
    double d = 0.0;
    for (idx k = 0; k < n; k++)
        d += x[k] * y[k];
    return d;
}

PyDoc_STRVAR(stribeck_score_doc,
"stribeck_score(t_edge, window, speed, latency, x_t, x_v, x_period_s, c1, c2, c3, engage_mm,\n"
"               gain, t_ref_s, t_start_s, sigma_x_mm, fine_dt_s, lag_s, a, b, t_break_s,\n"
"               speeds)\n"
"--\n\n"
"The largest one-sided score statistic for a Stribeck excess over ``speeds`` (a float64\n"
"array of w_s, rad/s) at the breakaway-constrained constant fit (a, b) whose breakaway is\n"
"t_break_s: amtlog.estimate.stribeck.score_numpy.");

/* stribeck_score's statistic into *best, without the GIL: lay_problem's status */
static int score_core(Inputs *in, double a, double b, double tz, const double *speeds,
                      idx ks, double *best_out)
{
    Problem pb;
    double *unused;
    int laid = lay_problem(&pb, in, 0, 0.0, 0, &unused);
    if (laid != LAID)
        return laid;
    idx n = in->n, nf = pb.nf;
    int cols = 3 + (int)ks + 1; /* [F_mean, t, 1, the Stribeck columns, y] */
    /* sf G GG (nf each) | z zw (n x cols each) | q (2 n) | r v (n each) | gz (ks) */
    size_t count = 3 * (size_t)nf + 2 * (size_t)cols * (size_t)n + 4 * (size_t)n + (size_t)ks;
    double *work = malloc(sizeof(double) * count);
    if (work == NULL)
        return NO_MEMORY;
    double *sf = work, *big_g = sf + nf, *big_gg = big_g + nf, *z = big_gg + nf;
    double *zw = z + (size_t)cols * (size_t)n, *q = zw + (size_t)cols * (size_t)n;
    double *r = q + 2 * (size_t)n, *v = r + n, *gz = v + n;
    const double *te = in->te, *win = in->win;
    /* the measured speed on the grid (Problem.speed_fine), then each w_s's columns as
     * stribeck.Columns.columns lays them: -GG's mean over each tooth period, and G at t0 */
    for (idx k = 0; k < n; k++)
        v[k] = te[k] - 0.5 * win[k];
    interp_sorted(pb.tf, nf, v, in->y, n, 0.0, 0.0, sf);
    double fdt = in->fdt;
    for (idx j = 0; j < ks; j++) {
        double ws = speeds[j], g_prev = 0.0, g_run = 0.0, gg_run = 0.0;
        for (idx i = 0; i < nf; i++) {
            double g = fading(sf[i] / ws);
            if (i > 0) {
                double g_new = g_run + 0.5 * (g + g_prev) * fdt;
                gg_run = gg_run + 0.5 * (g_new + g_run) * fdt;
                g_run = g_new;
            }
            big_g[i] = g_run;
            big_gg[i] = gg_run;
            g_prev = g;
        }
        gz[j] = interp_grid(tz, pb.tf, big_g, nf, pb.delta);
        for (idx k = 0; k < n; k++)
            z[(size_t)cols * (size_t)k + 3 + (size_t)j] = -period_mean(&pb, big_gg, te[k], win[k]);
    }
    for (idx k = 0; k < n; k++) {
        double *zk = z + (size_t)cols * (size_t)k;
        const double *pk = pb.z + 4 * k;
        zk[0] = pk[0];
        zk[1] = pk[1];
        zk[2] = pk[2];
        zk[cols - 1] = pk[3];
    }
    /* whitened at the constant fit (e = 0), the random walk from the breakaway on */
    double theta[4] = {a, b, 0.0, 0.0};
    whiten_columns(&pb, theta, interp_grid(tz, pb.tf, pb.walk, nf, pb.delta), z, cols, zw);
    /* the constrained constant load's regressors X M (loadmodel.Problem.constraint_map) */
    double f0 = -interp_grid(tz, pb.tf, pb.big_f, nf, pb.delta), dt0 = tz - pb.t_half;
    for (idx k = 0; k < n; k++) {
        const double *wk = zw + (size_t)cols * (size_t)k;
        q[k] = wk[0] + wk[2] * f0;
        q[n + k] = wk[1] + wk[2] * dt0;
        r[k] = wk[cols - 1];
    }
    int m = orthonormal(q, 2, n);
    project_out(r, q, m, n);
    double s2 = dot_of(r, r, n) / (double)(n - 2 > 1 ? n - 2 : 1);
    if (!(s2 > 1.0)) /* Python's max(1.0, s2): 1 for a nan too */
        s2 = 1.0;
    double best = 0.0;
    for (idx j = 0; j < ks; j++) {
        for (idx k = 0; k < n; k++) {
            const double *wk = zw + (size_t)cols * (size_t)k;
            v[k] = wk[3 + j] + gz[j] * wk[2];
        }
        project_out(v, q, m, n);
        double zz = dot_of(v, v, n), zr = dot_of(v, r, n);
        if (zz > 0 && zr > 0) { /* the direction of an excess dT > 0 */
            double stat = zr * zr / zz / s2;
            if (stat > best)
                best = stat;
        }
    }
    *best_out = best;
    free(work);
    return LAID;
}

static PyObject *stribeck_score(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *objs[6], *speeds_obj;
    Inputs in;
    Py_buffer sp_view;
    int have_sp = 0;
    double a, b, tz;
    in.got = 0;
    if (!PyArg_ParseTuple(args, "OOOOOOddddddddddddddO", &objs[0], &objs[1], &objs[2],
                          &objs[3], &objs[4], &objs[5], &in.x_period, &in.c1, &in.c2, &in.c3,
                          &in.engage, &in.gain, &in.t_half, &in.t_start, &in.sigma_x, &in.fdt,
                          &in.lag, &a, &b, &tz, &speeds_obj))
        return NULL;
    PyObject *result = NULL;
    idx ks;
    if (!get_buffer(speeds_obj, &sp_view, "speeds", &ks))
        return NULL;
    have_sp = 1;
    const double *speeds = sp_view.buf;
    if (ks < 1 || ks > MAX_WHITENED - 4) {
        PyErr_Format(PyExc_ValueError, "stribeck_score: 1 to %d speeds", MAX_WHITENED - 4);
        goto done;
    }
    if (!take_inputs(&in, objs, "stribeck_score"))
        goto done;
    int laid;
    double best;
    Py_BEGIN_ALLOW_THREADS
    laid = score_core(&in, a, b, tz, speeds, ks, &best);
    Py_END_ALLOW_THREADS
    if (!laid_or_raise(laid))
        goto done;
    result = PyFloat_FromDouble(best);

done:
    if (have_sp)
        PyBuffer_Release(&sp_view);
    scratch_trim();
    release_inputs(&in);
    return result;
}


/* --- glitch samples (outliers.glitches) ----------------------------------------------------- */

#define MAX_HALF_WINDOW 16

/* the median of the m (odd) values at x, nan where one is nan (numpy.median's rule) */
static double odd_median(const double *x, int m)
{
    double w[2 * MAX_HALF_WINDOW + 1];
    for (int i = 0; i < m; i++) {
        if (isnan(x[i]))
            return x[i];
        int j = i;
        while (j > 0 && w[j - 1] > x[i]) {
            w[j] = w[j - 1];
            j--;
        }
        w[j] = x[i];
    }
    return w[m / 2];
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

PyDoc_STRVAR(glitches_doc,
"glitches(v, floor, rel_floor, k, half, max_glitches)\n"
"--\n\n"
"Which samples of v are glitches: amtlog.outliers.glitches, the same arithmetic.  Returns the\n"
"bytes of a bool array (1 for a glitch).");

static PyObject *glitches(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *v_obj;
    double floor_, rel, k;
    int half, max_glitches;
    if (!PyArg_ParseTuple(args, "Odddii", &v_obj, &floor_, &rel, &k, &half, &max_glitches))
        return NULL;
    if (half < 0 || half > MAX_HALF_WINDOW) {
        PyErr_Format(PyExc_ValueError, "glitches: half must be 0 to %d", MAX_HALF_WINDOW);
        return NULL;
    }
    Py_buffer view;
    idx n;
    if (!get_buffer(v_obj, &view, "v", &n))
        return NULL;
    const double *v = view.buf;
    PyObject *out = PyBytes_FromStringAndSize(NULL, n);
    if (out == NULL)
        goto done;
    char *bad = PyBytes_AS_STRING(out);
    memset(bad, 0, (size_t)n);
    if (n < 2 * half + 2)
        goto done;
    /* w (n + 2 half: the bridged signal, padded) | med | dev | the good deviations */
    double *work = scratch_of(sizeof(double) * (4 * (size_t)n + 2 * (size_t)half));
    if (work == NULL) {
        Py_CLEAR(out);
        PyErr_NoMemory();
        goto done;
    }
    double *w = work, *med = w + n + 2 * half, *dev = med + n, *good = dev + n;
    int width = 2 * half + 1, found = 0;
    idx passes = n / 4 < max_glitches ? n / 4 : max_glitches;
    for (idx pass = 0; pass < passes; pass++) {
        /* the signal with the glitches found so far bridged (numpy.interp over the others) */
        double *wv = w + half;
        if (!found)
            memcpy(wv, v, sizeof(double) * (size_t)n);
        else {
            idx prev = -1; /* the last good sample before i */
            for (idx i = 0; i < n; i++) {
                if (!bad[i]) {
                    wv[i] = v[i];
                    prev = i;
                    continue;
                }
                idx next = i + 1;
                while (next < n && bad[next])
                    next++;
                if (prev < 0)
                    wv[i] = v[next]; /* before the first good sample: its value */
                else if (next >= n)
                    wv[i] = v[prev];
                else {
                    double xp[2] = {(double)prev, (double)next}, fp[2] = {v[prev], v[next]};
                    wv[i] = between((double)i, xp, fp, 0);
                }
            }
        }
        for (int j = 0; j < half; j++) {
            w[j] = wv[0];
            wv[n + j] = wv[n - 1];
        }
        idx m = 0;
        for (idx i = 0; i < n; i++) {
            med[i] = odd_median(w + i, width);
            dev[i] = fabs(v[i] - med[i]);
            if (!bad[i])
                good[m++] = dev[i];
        }
        /* numpy.median of the good deviations: nan if one is nan, else the middle one (the
         * mean of the middle two) */
        double sigma_med = NAN;
        int any_nan = 0;
        for (idx i = 0; i < m; i++)
            if (isnan(good[i])) {
                any_nan = 1;
                break;
            }
        if (!any_nan && m > 0) {
            qsort(good, (size_t)m, sizeof(double), cmp_double);
            sigma_med = m % 2 ? good[m / 2] : (good[m / 2 - 1] + good[m / 2]) / 2.0;
        }
        double base = k * (1.4826 * sigma_med) + floor_;
        /* numpy.argmax: the first largest ratio, or the first nan */
        idx worst = -1;
        double top = 0.0;
        int is_nan = 0;
        for (idx i = 0; i < n; i++) {
            double ratio = bad[i] ? 0.0 : dev[i] / (base + rel * fabs(med[i]));
            if (isnan(ratio)) {
                worst = i;
                is_nan = 1;
                break;
            }
            if (worst < 0 || ratio > top) {
                worst = i;
                top = ratio;
            }
        }
        if (is_nan || !(top > 1.0))
            break;
        bad[worst] = 1;
        found = 1;
    }

done:
    scratch_trim();
    PyBuffer_Release(&view);
    return out;
}


/* --- residual diagnostics (diagnostics.diagnose) -------------------------------------------- */

/* sum_{t >= k} x_t x_{t-k}: the autocovariance sums of diagnostics.acf (before its division) */
static double lagged_dot(const double *x, idx n, idx k)
{
    double d = 0.0;
    for (idx t = k; t < n; t++)
        d += x[t] * x[t - k];
    return d;
}

/* diagnostics.newey_west_lags of one column (mean removed) */
static idx nw_lags(const double *h, idx n)
{
    if (n < 3)
        return 0;
    idx pilot = (idx)(4.0 * pow((double)n / 100.0, 2.0 / 9.0));
    if (pilot > n - 1)
        pilot = n - 1;
    double s0 = 0.0, s1 = 0.0, first = lagged_dot(h, n, 0) / (double)n;
    for (idx k = 1; k <= pilot; k++) {
        double sk = lagged_dot(h, n, k) / (double)n;
        s0 += sk;
        s1 += (double)k * sk;
    }
    s0 = first + 2.0 * s0;
    s1 = 2.0 * s1;
    if (!(s0 > 0))
        return pilot;
    double r = s1 / s0;
    double gamma = 1.1447 * pow(r * r, 1.0 / 3.0);
    double best = gamma * pow((double)n, 1.0 / 3.0);
    idx lag = best >= (double)(n - 1) ? n - 1 : (idx)best; /* int(), then at most n - 1 */
    return lag < 0 ? 0 : lag;
}

/* exp(-2 pi i k / size) for k < size/2, the FFT's twiddles: kept between calls for the largest
 * size up to TWIDDLES_KEPT (a smaller power of 2 takes every (size/n)-th); larger, laid anew */
#define TWIDDLES_KEPT ((idx)1 << 16)
static _Thread_local double *twiddles = NULL;
static _Thread_local idx twiddles_size = 0;

static const double *twiddles_for(idx n, idx *stride, double **owned)
{
    *owned = NULL;
    if (n <= twiddles_size) {
        *stride = twiddles_size / n;
        return twiddles;
    }
    double *tw = malloc(sizeof(double) * (size_t)n);
    if (tw == NULL)
        return NULL;
    for (idx k = 0; k < n / 2; k++) {
        double ang = -2.0 * M_PI * (double)k / (double)n;
        tw[2 * k] = cos(ang);
        tw[2 * k + 1] = sin(ang);
    }
    *stride = 1;
    if (n <= TWIDDLES_KEPT) {
        free(twiddles);
        twiddles = tw;
        twiddles_size = n;
    } else
        *owned = tw;
    return tw;
}

/* in-place radix-2 FFT of n (a power of 2) complex values z (re, im interleaved: two arrays a
 * power of 2 apart alias in the cache), the sign of numpy's forward transform:
 * Z_m = sum_j z_j exp(-2 pi i j m / n); 0 when memory is short */
static int fft(double *z, idx n)
{
    idx stride;
    double *owned;
    const double *tw = twiddles_for(n, &stride, &owned);
    if (tw == NULL)
        return 0;
    for (idx i = 1, j = 0; i < n; i++) {
        idx bit = n >> 1;
        for (; j & bit; bit >>= 1)
            j ^= bit;
        j ^= bit;
        if (i < j) {
            double t = z[2 * i];
            z[2 * i] = z[2 * j];
            z[2 * j] = t;
            t = z[2 * i + 1];
            z[2 * i + 1] = z[2 * j + 1];
            z[2 * j + 1] = t;
        }
    }
    for (idx len = 2; len <= n; len <<= 1) {
        idx half = len >> 1, step = stride * (n / len);
        /* block by block, each in order (a sweep of the whole array per twiddle, the other way
         * round, was ten times slower: memory-bound) */
        for (idx i0 = 0; i0 < n; i0 += len)
            for (idx k = 0; k < half; k++) {
                /* exp(-2 pi i k / len), from the table (no recurrence: its error would grow) */
                double wr = tw[2 * k * step], wi = tw[2 * k * step + 1];
                double *a = z + 2 * (i0 + k), *b = a + 2 * half;
                double xr = b[0] * wr - b[1] * wi, xi = b[0] * wi + b[1] * wr;
                b[0] = a[0] - xr;
                b[1] = a[1] - xi;
                a[0] += xr;
                a[1] += xi;
            }
    }
    free(owned);
    return 1;
}

/* diagnostics._gls_power at one frequency */
static double gls_power(double c, double s, double yc, double ys, double s2r, double s2i,
                        double yy)
{
    double cc = 0.5 * (1.0 + s2r) - c * c;
    double ss = 0.5 * (1.0 - s2r) - s * s;
    double cs = 0.5 * s2i - c * s;
    double d = cc * ss - cs * cs;
    if (!(d > 1e-12))
        return 0.0;
    double p = (ss * yc * yc + cc * ys * ys - 2.0 * cs * yc * ys) / (yy * d);
    if (isnan(p))
        return p; /* numpy.clip keeps a nan */
    return p < 0.0 ? 0.0 : (p > 1.0 ? 1.0 : p);
}

/* diagnostics._gls_power of the direct sums (diagnostics._gls_sums) at frequency f */
static double gls_exact(const double *tc, const double *y, idx n, double f, double yy)
{
    double c1 = 0, s1 = 0, cy = 0, sy = 0, c2 = 0, cs = 0;
    for (idx k = 0; k < n; k++) {
        double ph = 2.0 * M_PI * (f * tc[k]);
        double c = cos(ph), s = sin(ph);
        c1 += c;
        s1 += s;
        cy += c * y[k];
        sy += s * y[k];
        c2 += c * c;
        cs += c * s;
    }
    double dn = (double)n;
    return gls_power(c1 / dn, s1 / dn, cy / dn, sy / dn, (2.0 * c2 - dn) / dn, 2.0 * cs / dn, yy);
}

/* diagnostics.dominant_frequency without its false-alarm probability: *f, *power and 0, or 1
 * (no band: nan, nan) or 2 (constant residuals: nan, 0); -1 when memory is short (no
 * exception set: it runs without the GIL) */
static int dominant(const double *t, const double *r, idx n, double f_min, double f_max,
                    double oversample, double *f_out, double *p_out)
{
    double tmin = INFINITY, tmax = -INFINITY;
    for (idx k = 0; k < n; k++) {
        tmin = t[k] < tmin ? t[k] : tmin;
        tmax = t[k] > tmax ? t[k] : tmax;
    }
    double span = n ? tmax - tmin : 0.0;
    if (n < 5 || !(span > 0) || !(0 <= f_min && f_min < f_max))
        return 1;
    double mean = 0.0;
    for (idx k = 0; k < n; k++)
        mean += r[k];
    mean /= (double)n;
    double *tc = malloc(sizeof(double) * 2 * (size_t)n);
    if (tc == NULL) {
        return -1;
    }
    double *y = tc + n, yy = 0.0;
    for (idx k = 0; k < n; k++) {
        tc[k] = t[k] - tmin;
        y[k] = r[k] - mean;
        yy += y[k] * y[k];
    }
    yy /= (double)n;
    if (!(yy > 0)) {
        free(tc);
        return 2;
    }
    double df = 1.0 / (oversample * span);
    double klo_d = floor(f_min / df), khi_d = ceil(f_max / df);
    idx k_lo = klo_d > 1 ? (idx)klo_d : 1;
    idx k_hi = khi_d > (double)(k_lo + 1) ? (idx)khi_d : k_lo + 1;
    idx kmax = 2 * k_hi;
    /* _fast_sums: 8+ nodes a cycle at the top frequency, a power of 2 */
    idx need = 8 * (kmax + 1) - 1, size = 1;
    while (size <= need)
        size <<= 1;
    /* z (size complex: the ones' grid real, y's imaginary) | each sample's first node and its
     * offset from it */
    double *z = calloc(2 * (size_t)size + 2 * (size_t)n, sizeof(double));
    if (z == NULL) {
        free(tc);
        return -1;
    }
    double *base_at = z + 2 * size, *d_at = base_at + n;
    /* _extirpolate of the ones (the real parts) and of y (the imaginary): Lagrange weights
     * over 6 nodes, spread in numpy.bincount's order (node by node, then sample by sample) */
    static const double denom[6] = {-120.0, 24.0, -12.0, 12.0, -24.0, 120.0};
    double dsize = (double)size;
    for (idx k = 0; k < n; k++) {
        double x = fmod(tc[k] * df * dsize, dsize);
        if (x < 0)
            x += dsize; /* numpy's % takes the divisor's sign */
        base_at[k] = floor(x) - 2.0;
        d_at[k] = x - base_at[k];
    }
    for (int o = 0; o < 6; o++)
        for (idx k = 0; k < n; k++) {
            idx base = (idx)base_at[k];
            double d = d_at[k], before = 1.0, after = 1.0;
            for (int j = 0; j < o; j++)
                before = j == 0 ? d - 0.0 : before * (d - (double)j);
            for (int j = 5; j > o; j--)
                after = j == 5 ? d - 5.0 : after * (d - (double)j);
            double w = before * after / denom[o];
            idx at = (base + o) % size;
            if (at < 0)
                at += size;
            z[2 * at] += w;
            z[2 * at + 1] += w * y[k];
        }
    if (!fft(z, size)) {
        free(tc);
        free(z);
        return -1;
    }
    /* the two real transforms from the one complex one, conjugated (sum G e^{+i...}), / n:
     * s1 = A*(m)/n, sy = B*(m)/n with A = (Z_m + conj Z_{-m})/2, B = (Z_m - conj Z_{-m})/(2i) */
    double dn = (double)n, best = -1.0;
    idx i_best = 0, count = k_hi - k_lo + 1;
    double *power = malloc(sizeof(double) * (size_t)count);
    if (power == NULL) {
        free(tc);
        free(z);
        return -1;
    }
#define SUMS(m, a_re, a_im, b_re, b_im)                                                        \
    do {                                                                                       \
        idx m_ = (m), q_ = m_ ? size - m_ : 0;                                                 \
        double zr = z[2 * m_], zi = z[2 * m_ + 1], wr = z[2 * q_], wi = -z[2 * q_ + 1];        \
        a_re = 0.5 * (zr + wr) / dn;                                                           \
        a_im = -(0.5 * (zi + wi)) / dn;                                                        \
        b_re = 0.5 * (zi - wi) / dn;                                                           \
        b_im = (0.5 * (zr - wr)) / dn;                                                         \
    } while (0)
    for (idx j = 0; j < count; j++) {
        idx k = k_lo + j;
        double ar, ai, br, bi, a2r, a2i, unused_r, unused_i;
        SUMS(k, ar, ai, br, bi);
        SUMS(2 * k, a2r, a2i, unused_r, unused_i);
        (void)unused_r;
        (void)unused_i;
        power[j] = gls_power(ar, ai, br, bi, a2r, a2i, yy);
        if (!isnan(best) && (power[j] > best || isnan(power[j]))) { /* numpy.argmax */
            best = power[j];
            i_best = j;
        }
    }
#undef SUMS
    double shift = 0.0;
    if (0 < i_best && i_best < count - 1) {
        double a = power[i_best - 1], b = power[i_best], c = power[i_best + 1];
        if (a - 2 * b + c < 0) {
            shift = 0.5 * (a - c) / (a - 2 * b + c);
            shift = shift < -0.5 ? -0.5 : (shift > 0.5 ? 0.5 : shift);
        }
    }
    double k_best = (double)(k_lo + i_best);
    double cands[2] = {k_best * df, (k_best + shift) * df};
    double e0 = gls_exact(tc, y, n, cands[0], yy), e1 = gls_exact(tc, y, n, cands[1], yy);
    int j = (e1 > e0 || (isnan(e1) && !isnan(e0))) ? 1 : 0;
    *f_out = cands[j];
    *p_out = j ? e1 : e0;
    free(power);
    free(z);
    free(tc);
    return 0;
}

PyDoc_STRVAR(diagnostics_doc,
"diagnostics(resid, t, u, lags, maxlag, f_min_hz, f_max_hz, oversample)\n"
"--\n\n"
"The numbers behind diagnostics.diagnose (n >= 4 residuals at instants t, the input u):\n"
"(q, lag1, ess, xcorr, xcorr_lag, f_hz, power, status): the Ljung-Box statistic over\n"
"``lags`` lags (nan for constant residuals), the lag-1 autocorrelation, the effective sample\n"
"size, the largest cross-correlation with u within +-maxlag and its lag (nan, 0 where either\n"
"is constant), and the Lomb-Scargle peak on f_min..f_max with its power; status 1 where the\n"
"band or the instants leave no periodogram (nan, nan), 2 for constant residuals (nan, 0).");

/* What diagnostics() computes, without the GIL */
typedef struct {
    double q, lag1, ess, xc, f_hz, power;
    idx xc_lag;
    int status;
} Diagnostics;

/* diagnostics()'s numbers into *out; dominant()'s status (-1: memory is short) */
static int diagnostics_core(const double *r, const double *t, const double *u, idx n, idx lags,
                            idx maxlag, double f_min, double f_max, double oversample,
                            Diagnostics *out)
{
    double *x = malloc(sizeof(double) * 2 * (size_t)n);
    if (x == NULL)
        return -1;
    double *yv = x + n, mr = 0.0, mu = 0.0;
    for (idx k = 0; k < n; k++) {
        mr += r[k];
        mu += u[k];
    }
    mr /= (double)n;
    mu /= (double)n;
    for (idx k = 0; k < n; k++) {
        x[k] = r[k] - mr;
        yv[k] = u[k] - mu;
    }
    double dn = (double)n, c0 = lagged_dot(x, n, 0);
    /* Ljung-Box and the lag-1 autocorrelation (diagnostics.acf: nan beyond lag 0 if c0 = 0) */
    double q = NAN, lag1 = NAN;
    if (c0 > 0) {
        double sum = 0.0;
        for (idx k = 1; k <= lags; k++) {
            double rho = lagged_dot(x, n, k) / c0;
            sum += rho * rho / (double)(n - k);
        }
        q = dn * (dn + 2.0) * sum;
        lag1 = lagged_dot(x, n, 1) / c0;
    }
    /* effective_sample_size: the Bartlett-weighted autocorrelations up to the Newey-West lag */
    double ess = dn;
    idx lag = nw_lags(x, n);
    if (lag > n - 1)
        lag = n - 1;
    if (c0 > 0) {
        double sum = 0.0;
        for (idx k = 1; k <= lag; k++)
            sum += (1.0 - (double)k / ((double)lag + 1.0)) * (lagged_dot(x, n, k) / c0);
        double tau = 1.0 + 2.0 * sum;
        tau = tau > 1.0 ? tau : 1.0;
        ess = dn / (tau < dn ? tau : dn);
    }
    /* xcorr_max: c_L = sum_t x_{t+L} y_t over L = -maxlag..maxlag, the first largest |c| */
    double xc = NAN;
    idx xc_lag = 0;
    double norm = sqrt(lagged_dot(x, n, 0) * lagged_dot(yv, n, 0));
    if (norm > 0) {
        idx ml = maxlag < n - 1 ? maxlag : n - 1;
        double top = -1.0;
        for (idx lg = -ml; lg <= ml; lg++) {
            double c = 0.0;
            if (lg >= 0)
                for (idx tt = 0; tt + lg < n; tt++)
                    c += x[tt + lg] * yv[tt];
            else
                for (idx tt = -lg; tt < n; tt++)
                    c += x[tt + lg] * yv[tt];
            double v = c / norm;
            if (!isnan(top) && (fabs(v) > top || isnan(v))) { /* numpy.argmax */
                top = fabs(v);
                xc = v;
                xc_lag = lg;
            }
        }
    }
    double f_hz = NAN, power = NAN;
    int status = dominant(t, r, n, f_min, f_max, oversample, &f_hz, &power);
    free(x);
    if (status == 2)
        power = 0.0;
    out->q = q;
    out->lag1 = lag1;
    out->ess = ess;
    out->xc = xc;
    out->xc_lag = xc_lag;
    out->f_hz = f_hz;
    out->power = power;
    out->status = status;
    return status;
}

static PyObject *diagnostics_(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *objs[3];
    Py_buffer b[3];
    int got = 0;
    idx lens[3], lags, maxlag;
    double f_min, f_max, oversample;
    if (!PyArg_ParseTuple(args, "OOOnnddd", &objs[0], &objs[1], &objs[2], &lags, &maxlag,
                          &f_min, &f_max, &oversample))
        return NULL;
    static const char *names[3] = {"resid", "t", "u"};
    PyObject *result = NULL;
    for (; got < 3; got++)
        if (!get_buffer(objs[got], &b[got], names[got], &lens[got]))
            goto done;
    idx n = lens[0];
    if (lens[1] != n || lens[2] != n || n < 4 || lags < 1 || lags >= n || maxlag < 0) {
        PyErr_SetString(PyExc_ValueError,
                        "diagnostics: fewer than 4 residuals, lengths that differ, or lags "
                        "out of range");
        goto done;
    }
    Diagnostics d;
    int status;
    Py_BEGIN_ALLOW_THREADS
    status = diagnostics_core(b[0].buf, b[1].buf, b[2].buf, n, lags, maxlag, f_min, f_max,
                              oversample, &d);
    Py_END_ALLOW_THREADS
    if (status < 0) {
        PyErr_NoMemory();
        goto done;
    }
    result = Py_BuildValue("(ddddnddi)", d.q, d.lag1, d.ess, d.xc, d.xc_lag, d.f_hz, d.power,
                           d.status);

done:
    for (int i = 0; i < got; i++)
        PyBuffer_Release(&b[i]);
    return result;
}


/* --- the Newey-West covariance (diagnostics.newey_west_cov) --------------------------------- */

#define HAC_MAX_P 4
#define PREWHITEN_MAX 0.97 /* diagnostics._PREWHITEN_MAX */
/* a least-squares design this near rank deficiency (its R's smallest diagonal against its
 * largest) is left to numpy, whose lstsq then cuts singular values */
#define HAC_RANK_TOL 1e-10

/* c = a b for p x p matrices (row-major), numpy's order of sums */
static void mat_mul(const double *a, const double *b, int p, double *c)
{
    for (int i = 0; i < p; i++)
        for (int j = 0; j < p; j++) {
            double d = a[i * p] * b[j];
            for (int k = 1; k < p; k++)
                d += a[i * p + k] * b[k * p + j];
            c[i * p + j] = d;
        }
}

/* sum_t h_t h_{t-k}^T of the m rows of h (m x p, row-major): g[i][j] = sum_t h[t][i] h[t-k][j] */
static void lagged_outer(const double *h, idx m, int p, idx k, double *g)
{
    double acc[HAC_MAX_P * HAC_MAX_P] = {0.0};
    for (idx t = k; t < m; t++) {
        const double *a = h + (size_t)p * (size_t)t, *b = h + (size_t)p * (size_t)(t - k);
        for (int i = 0; i < p; i++)
            for (int j = 0; j < p; j++)
                acc[i * p + j] += a[i] * b[j];
    }
    memcpy(g, acc, sizeof(double) * (size_t)(p * p));
}

/* the singular value decomposition a = U diag(s) V^T of a p x p matrix by one-sided Jacobi
 * rotations: w (p x p, row-major) holds U diag(s) on return, its columns' norms s; v V */
static void jacobi_svd(const double *a, int p, double *w, double *v, double *sv)
{
    memcpy(w, a, sizeof(double) * (size_t)(p * p));
    for (int i = 0; i < p; i++)
        for (int j = 0; j < p; j++)
            v[i * p + j] = i == j ? 1.0 : 0.0;
    for (int sweep = 0; sweep < 60; sweep++) {
        int rotated = 0;
        for (int i = 0; i < p - 1; i++)
            for (int j = i + 1; j < p; j++) {
                double al = 0.0, be = 0.0, ga = 0.0;
                for (int k = 0; k < p; k++) {
                    al += w[k * p + i] * w[k * p + i];
                    be += w[k * p + j] * w[k * p + j];
                    ga += w[k * p + i] * w[k * p + j];
                }
                if (ga == 0.0 || fabs(ga) <= 1e-17 * sqrt(al * be))
                    continue;
                rotated = 1;
                double zeta = (be - al) / (2.0 * ga);
                double t = (zeta >= 0 ? 1.0 : -1.0) / (fabs(zeta) + sqrt(1.0 + zeta * zeta));
                double c = 1.0 / sqrt(1.0 + t * t), sn = c * t;
                for (int k = 0; k < p; k++) {
                    double wi = w[k * p + i], wj = w[k * p + j];
                    w[k * p + i] = c * wi - sn * wj;
                    w[k * p + j] = sn * wi + c * wj;
                    double vi = v[k * p + i], vj = v[k * p + j];
                    v[k * p + i] = c * vi - sn * vj;
                    v[k * p + j] = sn * vi + c * vj;
                }
            }
        if (!rotated)
            break;
    }
    for (int j = 0; j < p; j++) {
        double s2 = 0.0;
        for (int k = 0; k < p; k++)
            s2 += w[k * p + j] * w[k * p + j];
        sv[j] = sqrt(s2);
    }
}

/* diagnostics.newey_west_cov(x, u).cov_hac (prewhitened, its own bandwidth) into cov (p x p);
 * 1, or 0 where numpy is to decide (a singular or nearly rank-deficient design, or memory
 * short: numpy then raises or cuts as it does).  No Python API: it runs without the GIL. */
static int hac_core(const double *x, const double *u, idx n, int p, double *cov)
{
    double gram[HAC_MAX_P * HAC_MAX_P], bread[HAC_MAX_P * HAC_MAX_P];
    for (int i = 0; i < p; i++)
        for (int j = 0; j < p; j++) {
            double d = 0.0;
            for (idx t = 0; t < n; t++)
                d += x[(size_t)p * t + i] * x[(size_t)p * t + j];
            gram[i * p + j] = d;
        }
    if (!invert(gram, bread, p))
        return 0;
    idx m = n - 1;
    /* h = x u, then q (m x p, column after column) = h[:-1] for its QR, and e = h[1:] */
    double *h = malloc(sizeof(double) * ((size_t)n * (size_t)p * 2 + (size_t)m * (size_t)p + (size_t)m));
    if (h == NULL)
        return 0;
    double *q = h + (size_t)n * (size_t)p, *e = q + (size_t)m * (size_t)p, *col = e + (size_t)m * (size_t)p;
    for (idx t = 0; t < n; t++)
        for (int j = 0; j < p; j++)
            h[(size_t)p * t + j] = x[(size_t)p * t + j] * u[t];
    /* a = lstsq(h[:-1], h[1:])^T: h[:-1] = Q R (Gram-Schmidt, twice), B = R^-1 Q^T h[1:] */
    double r[HAC_MAX_P * HAC_MAX_P] = {0.0};
    for (int j = 0; j < p; j++) {
        double *qj = q + (size_t)j * (size_t)m;
        for (idx t = 0; t < m; t++)
            qj[t] = h[(size_t)p * t + j];
        for (int twice = 0; twice < 2; twice++)
            for (int i = 0; i < j; i++) {
                const double *qi = q + (size_t)i * (size_t)m;
                double d = 0.0;
                for (idx t = 0; t < m; t++)
                    d += qi[t] * qj[t];
                r[i * p + j] += d;
                for (idx t = 0; t < m; t++)
                    qj[t] -= d * qi[t];
            }
        double norm = 0.0;
        for (idx t = 0; t < m; t++)
            norm += qj[t] * qj[t];
        norm = sqrt(norm);
        r[j * p + j] = norm;
        if (!(norm > 0.0)) {
            free(h);
            return 0;
        }
        for (idx t = 0; t < m; t++)
            qj[t] /= norm;
    }
    double rmax = 0.0, rmin = INFINITY;
    for (int j = 0; j < p; j++) {
        rmax = fabs(r[j * p + j]) > rmax ? fabs(r[j * p + j]) : rmax;
        rmin = fabs(r[j * p + j]) < rmin ? fabs(r[j * p + j]) : rmin;
    }
    if (!(rmin > HAC_RANK_TOL * rmax)) {
        free(h);
        return 0;
    }
    /* Q^T h[1:] (p x p), then back substitution: B[:, c] for each column c of h[1:] */
    double qth[HAC_MAX_P * HAC_MAX_P], b[HAC_MAX_P * HAC_MAX_P], a[HAC_MAX_P * HAC_MAX_P];
    for (int i = 0; i < p; i++) {
        const double *qi = q + (size_t)i * (size_t)m;
        for (int c = 0; c < p; c++) {
            double d = 0.0;
            for (idx t = 0; t < m; t++)
                d += qi[t] * h[(size_t)p * (t + 1) + c];
            qth[i * p + c] = d;
        }
    }
    for (int c = 0; c < p; c++)
        for (int i = p - 1; i >= 0; i--) {
            double d = qth[i * p + c];
            for (int k = i + 1; k < p; k++)
                d -= r[i * p + k] * b[k * p + c];
            b[i * p + c] = d / r[i * p + i];
        }
    for (int i = 0; i < p; i++) /* a = B^T */
        for (int j = 0; j < p; j++)
            a[i * p + j] = b[j * p + i];
    /* the singular values capped: a = U min(s, 0.97) V^T */
    double w[HAC_MAX_P * HAC_MAX_P], v[HAC_MAX_P * HAC_MAX_P], sv[HAC_MAX_P];
    jacobi_svd(a, p, w, v, sv);
    for (int i = 0; i < p; i++)
        for (int j = 0; j < p; j++) {
            double d = 0.0;
            for (int k = 0; k < p; k++)
                if (sv[k] > 0.0)
                    d += w[i * p + k] * (sv[k] < PREWHITEN_MAX ? 1.0 : PREWHITEN_MAX / sv[k]) *
                         v[j * p + k];
            a[i * p + j] = d;
        }
    /* e = h[1:] - h[:-1] a^T; the bandwidth, the largest of its columns' */
    for (idx t = 0; t < m; t++)
        for (int i = 0; i < p; i++) {
            double d = 0.0;
            for (int k = 0; k < p; k++)
                d += h[(size_t)p * t + k] * a[i * p + k];
            e[(size_t)p * t + i] = h[(size_t)p * (t + 1) + i] - d;
        }
    idx lag = 0;
    for (int j = 0; j < p; j++) {
        for (idx t = 0; t < m; t++)
            col[t] = e[(size_t)p * t + j];
        idx l = nw_lags(col, m);
        lag = l > lag ? l : lag;
    }
    if (lag > m - 1)
        lag = m - 1;
    /* the Bartlett sum over e, recoloured by (I - a)^-1 */
    double sum[HAC_MAX_P * HAC_MAX_P], g[HAC_MAX_P * HAC_MAX_P];
    lagged_outer(e, m, p, 0, sum);
    for (idx k = 1; k <= lag; k++) {
        lagged_outer(e, m, p, k, g);
        double wt = 1.0 - (double)k / ((double)lag + 1.0);
        for (int i = 0; i < p; i++)
            for (int j = 0; j < p; j++)
                sum[i * p + j] += wt * (g[i * p + j] + g[j * p + i]);
    }
    free(h);
    double ia[HAC_MAX_P * HAC_MAX_P] = {0.0}, color[HAC_MAX_P * HAC_MAX_P];
    for (int i = 0; i < p; i++)
        for (int j = 0; j < p; j++)
            ia[i * p + j] = (i == j ? 1.0 : 0.0) - a[i * p + j];
    if (!invert(ia, color, p))
        return 0;
    double ct[HAC_MAX_P * HAC_MAX_P], t1[HAC_MAX_P * HAC_MAX_P], sc[HAC_MAX_P * HAC_MAX_P];
    for (int i = 0; i < p; i++)
        for (int j = 0; j < p; j++)
            ct[i * p + j] = color[j * p + i];
    mat_mul(color, sum, p, t1);
    mat_mul(t1, ct, p, sc);
    mat_mul(bread, sc, p, t1);
    mat_mul(t1, bread, p, cov);
    double scale = (double)n / (double)(n - p);
    for (int i = 0; i < p * p; i++)
        cov[i] *= scale;
    return 1;
}

PyDoc_STRVAR(hac_doc,
"hac(x, u)\n"
"--\n\n"
"diagnostics.newey_west_cov(x, u).cov_hac of the design x (n x p, p <= 4, n > p + 1, float64\n"
"C-contiguous) and residuals u (n): the bytes of the p x p covariance, or None where numpy is\n"
"to decide (a singular or nearly rank-deficient design).");

static PyObject *hac(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *x_obj, *u_obj;
    int p;
    if (!PyArg_ParseTuple(args, "OOi", &x_obj, &u_obj, &p))
        return NULL;
    Py_buffer bx, bu;
    idx lx, lu;
    if (!get_buffer(x_obj, &bx, "x", &lx))
        return NULL;
    if (!get_buffer(u_obj, &bu, "u", &lu)) {
        PyBuffer_Release(&bx);
        return NULL;
    }
    PyObject *result = NULL;
    if (p < 1 || p > HAC_MAX_P || lx != lu * p || lu <= p + 1) {
        PyErr_Format(PyExc_ValueError, "hac: an n x p design (p 1 to %d, n > p + 1) and n residuals",
                     HAC_MAX_P);
        goto done;
    }
    double cov[HAC_MAX_P * HAC_MAX_P];
    int ok;
    Py_BEGIN_ALLOW_THREADS
    ok = hac_core(bx.buf, bu.buf, lu, p, cov);
    Py_END_ALLOW_THREADS
    if (ok)
        result = bytes_of(cov, p * p);
    else {
        Py_INCREF(Py_None);
        result = Py_None;
    }

done:
    PyBuffer_Release(&bx);
    PyBuffer_Release(&bu);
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

PyDoc_STRVAR(release_scratch_doc,
"release_scratch()\n"
"--\n\n"
"Give back the calling thread's scratch area and FFT twiddles (kept between calls, one set\n"
"per thread): a thread that is done with the fits calls it before it ends.");

static PyObject *release_scratch(PyObject *self, PyObject *unused)
{
    (void)self;
    (void)unused;
    free(scratch);
    scratch = NULL;
    scratch_bytes = 0;
    free(twiddles);
    twiddles = NULL;
    twiddles_size = 0;
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"release_scratch", release_scratch, METH_NOARGS, release_scratch_doc},
    {"fit", fit, METH_VARARGS, fit_doc},
    {"model_fit", model_fit, METH_VARARGS, model_fit_doc},
    {"stribeck_fit", stribeck_fit, METH_VARARGS, stribeck_fit_doc},
    {"stribeck_fits", stribeck_fits, METH_VARARGS, stribeck_fits_doc},
    {"stribeck_score", stribeck_score, METH_VARARGS, stribeck_score_doc},
    {"glitches", glitches, METH_VARARGS, glitches_doc},
    {"diagnostics", diagnostics_, METH_VARARGS, diagnostics_doc},
    {"hac", hac, METH_VARARGS, hac_doc},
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
