/* The path reference for one robot (pixelpath/path/_kernel.py): the windowed closest point on the
 * quadratic segments (closest1, _roots1) and the reference frame with the speed profile (frame1).
 *
 * The same operations as the Python float forms, in their order. The path is a PathSet's packed
 * rows: closest (N, 18), frame (N, 18) and bounds (2, N) = (s_end, s0), a path's segments
 * start .. sent - 1 followed by a sentinel at sent whose bounds are +inf. */
#ifndef PIXELPATH_PATH_H
#define PIXELPATH_PATH_H

#include <math.h>

#define PATH_NC 18 /* closest channels */
#define PATH_NF 18 /* frame channels */
#define PATH_LINEAR_RTOL 1e-12

typedef struct {
    const double *closest; /* (N, 18) */
    const double *frame;   /* (N, 18) */
    const double *s_end;   /* (N,) */
    const double *s0;      /* (N,) */
    const double *gl;      /* 16 Gauss-Legendre nodes on [0, 1], then their 16 weights */
    double half_sqrt3;
} PathData;

/* the follower's options of one robot */
typedef struct {
    double speed, end_sq, two_decel, decel, window, arc_timing, dt;
} PathOpt;

static double path_clip01(double x) { return x < 0.0 ? 0.0 : (x > 1.0 ? 1.0 : x); }

/* _roots1: the stationary points of one cubic (1 or 3 values in xs), Newton-polished */
static int path_roots(const PathData *pd, double k3, double k2, double k1, double k0,
                      const double *cubic, double *xs) {
    const double k32 = cubic[0], inv_k3 = cubic[1], shift = cubic[2], shift2 = cubic[3];
    const double shift3 = cubic[4], k3_3 = cubic[5], k2_2 = cubic[6];
    int n;
    if (k32 <= PATH_LINEAR_RTOL * (fabs(k1) + fabs(k0))) {
        xs[0] = k1 != 0.0 ? -k0 / k1 : 0.0;
        n = 1;
    } else if (k3 == 0.0) {
        xs[0] = 0.0;
        n = 1;
    } else {
        double c = k1 * inv_k3;
        double p3 = c / 3.0 - shift2;
        double q2 = shift3 + 0.5 * (k0 * inv_k3 - shift * c);
        double disc = q2 * q2 + p3 * p3 * p3;
        if (disc <= 0.0) {
            double neg_p3 = -p3 > 0.0 ? -p3 : 0.0;
            double root_p = sqrt(neg_p3);
            double cube = neg_p3 * root_p;
            double cos3 = -q2 / (cube > 0.0 ? cube : 1.0);
            cos3 = cos3 < -1.0 ? -1.0 : (cos3 > 1.0 ? 1.0 : cos3);
            double theta = acos(cos3) / 3.0;
            double r_cos = 2.0 * root_p * cos(theta);
            double r_sin = 2.0 * root_p * sin(theta);
            double half_cos = -0.5 * r_cos, half_sin = pd->half_sqrt3 * r_sin;
            xs[0] = r_cos - shift;
            xs[1] = half_cos + half_sin - shift;
            xs[2] = half_cos - half_sin - shift;
            n = 3;
        } else {
            double u = cbrt(-q2 - copysign(sqrt(disc), q2));
            if (u == 0.0) {
                xs[0] = 0.0;
                n = 1;
            } else {
                double real = u - p3 / u;
                xs[0] = real - shift;
                xs[1] = -0.5 * real - shift;
                n = 2;
            }
        }
    }
    for (int i = 0; i < n; i++) {
        double x = xs[i];
        if (x - x != 0.0) x = 0.0;
        double g = ((k3 * x + k2) * x + k1) * x + k0;
        double dg = (k3_3 * x + k2_2) * x + k1;
        if (dg != 0.0) {
            double x_new = x - g / dg;
            double g_new = ((k3 * x_new + k2) * x_new + k1) * x_new + k0;
            if (fabs(g_new) < fabs(g)) {
                x = x_new;
                dg = (k3_3 * x + k2_2) * x + k1;
                if (dg != 0.0) {
                    x_new = x - g_new / dg;
                    if (fabs(((k3 * x_new + k2) * x_new + k1) * x_new + k0) < fabs(g_new)) x = x_new;
                }
            }
        }
        xs[i] = x;
    }
    return n;
}

/* closest1: the closest point to (qu, qv) with s in [lo, hi] over the segments from first while
 * s0 <= hi; returns the segment, *s_out its parameter */
static long path_closest(const PathData *pd, long first, double qu, double qv, double lo,
                         double hi, double *s_out) {
    double best = INFINITY, best_x = 0.0;
    long best_j = first;
    for (long j = first; pd->s0[j] <= hi; j++) {
        const double *row = pd->closest + PATH_NC * j;
        const double s0 = row[0], h = row[1], a0u = row[2], a0v = row[3], au = row[4];
        const double av = row[5], bu = row[6], bv = row[7], k3 = row[8], k2 = row[9];
        const double bb = row[10];
        double cu = a0u - qu, cv = a0v - qv;
        double x0 = path_clip01((lo - s0) / h);
        double x1 = path_clip01((hi - s0) / h);
        double du = (au * x0 + bu) * x0 + cu, dv = (av * x0 + bv) * x0 + cv;
        double seg_best = du * du + dv * dv, seg_x = x0;
        du = (au * x1 + bu) * x1 + cu;
        dv = (av * x1 + bv) * x1 + cv;
        double d2 = du * du + dv * dv;
        if (d2 < seg_best) {
            seg_best = d2;
            seg_x = x1;
        }
        double xs[3];
        int n = path_roots(pd, k3, k2, bb + 2.0 * (au * cu + av * cv), bu * cu + bv * cv, row + 11,
                           xs);
        for (int i = 0; i < n; i++) {
            double r = xs[i];
            double x = r < x0 ? x0 : (r > x1 ? x1 : r);
            du = (au * x + bu) * x + cu;
            dv = (av * x + bv) * x + cv;
            d2 = du * du + dv * dv;
            if (d2 < seg_best) {
                seg_best = d2;
                seg_x = x;
            }
        }
        if (seg_best < best) {
            best = seg_best;
            best_j = j;
            best_x = seg_x;
        }
    }
    *s_out = pd->s0[best_j] + best_x * pd->closest[PATH_NC * best_j + 1];
    return best_j;
}

/* frame1 at progress s (segment hint j, path segments start .. sent - 1): out[12]; returns 0, or
 * -1 at a cusp (|c'| = 0, where the Python float form raises ZeroDivisionError; out[6] = s only) */
static int path_frame(const PathData *pd, const PathOpt *opt, double s_max, double length_px,
                      long start, long sent, double s, long j, double *out) {
    double sc = s < 0.0 ? 0.0 : (s > s_max ? s_max : s);
    out[6] = s;
    while (j < sent - 1 && pd->s0[j + 1] <= sc) j++; /* FloatPath.locate */
    while (j > start && pd->s0[j] > sc) j--;
    const double *f = pd->frame + PATH_NF * j;
    const double s0 = f[0], a2u = f[1], a2v = f[2], a1u = f[3], a1v = f[4], a0u = f[5];
    const double a0v = f[6], arc0 = f[9], closed = f[10], t0 = f[11], e = f[12], e_sq = f[13];
    const double safe_e = f[14], has_e = f[15], half = f[16], f0 = f[17];
    double sigma = sc - s0;
    double d1u = 2.0 * a2u * sigma + a1u;
    double d1v = 2.0 * a2v * sigma + a1v;
    double arc;
    if (closed != 0.0) {
        double t1 = sigma + t0;
        double f1 = t1 * hypot(t1, e);
        if (has_e != 0.0) f1 += e_sq * asinh(t1 / safe_e);
        arc = arc0 + half * (f1 - f0);
    } else {
        double total = 0.0, wu = 2.0 * a2u, wv = 2.0 * a2v;
        for (int k = 0; k < 16; k++) {
            double node = sigma * pd->gl[k];
            total += hypot(wu * node + a1u, wv * node + a1v) * pd->gl[16 + k];
        }
        arc = arc0 + sigma * total;
    }
    double remaining = length_px - arc;
    double d2u = 2.0 * a2u, d2v = 2.0 * a2v;
    double norm2 = d1u * d1u + d1v * d1v;
    double norm = sqrt(norm2);
    if (norm == 0.0) return -1;
    double ramp = sqrt(opt->end_sq + opt->two_decel * (remaining > 0.0 ? remaining : 0.0));
    double speed, dspeed;
    if (ramp < opt->speed) {
        speed = ramp;
        dspeed = -opt->decel;
    } else {
        speed = opt->speed;
        dspeed = 0.0;
    }
    double s_dot, s_ddot, travel;
    if (opt->arc_timing != 0.0) {
        s_dot = speed / norm;
        s_ddot = dspeed / norm - speed * speed * (d1u * d2u + d1v * d2v) / (norm2 * norm2);
        travel = speed * opt->dt;
    } else {
        s_dot = speed;
        s_ddot = dspeed * norm;
        travel = speed * norm * opt->dt;
    }
    double sd2 = s_dot * s_dot;
    out[0] = (a2u * sigma + a1u) * sigma + a0u;
    out[1] = (a2v * sigma + a1v) * sigma + a0v;
    out[2] = d1u * s_dot;
    out[3] = d1v * s_dot;
    out[4] = d2u * sd2 + d1u * s_ddot;
    out[5] = d2v * sd2 + d1v * s_ddot;
    out[6] = s;
    out[7] = arc;
    out[8] = remaining;
    out[9] = d1u / norm;
    out[10] = d1v / norm;
    out[11] = (remaining <= travel || s >= s_max) ? 1.0 : 0.0;
    return 0;
}

/* PathFollower.advance1 after its first call: the window, the closest point, max(s, s_prev), and
 * the frame. *first is the window cursor (updated); returns path_frame's code. */
static int path_advance(const PathData *pd, const PathOpt *opt, double s_max, double length_px,
                        long start, long sent, double s_prev, long *first, double qu, double qv,
                        double *out) {
    double lo = s_prev < 0.0 ? 0.0 : (s_prev > s_max ? s_max : s_prev);
    double hi = lo + opt->window;
    hi = hi > s_max ? s_max : hi;
    long f = *first < start ? start : *first;
    while (pd->s_end[f] < lo) f++; /* FloatPath.first_segment (the sentinel's bound is inf) */
    *first = f;
    double s;
    long j = path_closest(pd, f, qu, qv, lo, hi, &s);
    if (!(s > s_prev)) s = s_prev;
    return path_frame(pd, opt, s_max, length_px, start, sent, s, j, out);
}

#endif
