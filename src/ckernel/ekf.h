/* The EKF's step for one robot (pixelpath/estimation/ekf.py, EkfObserver.step1), in C.
 *
 * Every function is the Python float form's, operation for operation and in its order (the
 * comments name the Python function); compiled without floating-point contraction it gives the
 * same floats, up to the last bit of libm's sin/cos/atan2 against those Python calls (the same
 * libm: none).
 *
 * One robot's state is a row of EKF_NS doubles (the layout below); the parameters a row of
 * EKF_NP doubles (EkfPrm). The shared command history lives in a (K, R, 2) table of the speeds
 * and turn rates sent; which of its slots a propagation goes through (a "plan") is decided in
 * Python, where the history's times are (CEkfObserver._plan).
 */
#ifndef PIXELPATH_EKF_H
#define PIXELPATH_EKF_H

#include <math.h>

#include "ekf_gen.h"

/* the state row */
#define EKF_X 0       /* u, v, phi, nu, k, b */
#define EKF_P 6       /* the 21 upper-triangle entries of P */
#define EKF_CMD 27    /* the command in force at the delayed time: speed, turn */
#define EKF_ANCHOR 29 /* where the track started (u, v) */
#define EKF_TRACKED 31
#define EKF_ALIGNED 32
#define EKF_GATED 33
#define EKF_MISSES 34
#define EKF_LAST_T 35
#define EKF_NOW 36   /* output: u, v, u_dot, v_dot at the arrival time */
#define EKF_AHEAD 40 /* output: the same lead_s later */
#define EKF_NS 44

typedef struct {
    double l11, l12, l22, p1, p2, cu, cv, s; /* the image model's coefficients */
    double a;                                /* lag factor of a command boundary */
    double r, rh;                            /* measurement variances: position, heading */
    double qp, qk, qb;                       /* per second: position, scale walk, bias walk */
    double sn2, tn2;                         /* speed noise (fraction)^2, turn noise^2 */
    double align2, gate, reacquire, latency, lead;
    double prior[21];
} EkfPrm;
#define EKF_NP 42

#define EKF_MAX_MEASUREMENT_PX 1e6
#define EKF_MAX_COMMAND_MPS 100.0
#define EKF_MAX_VARIANCE 1e12
#define EKF_SCALE_MIN 0.5
#define EKF_SCALE_MAX 2.0
#define EKF_MAX_BIAS 1.0
#define EKF_SPEED_FLOOR2 1e-6

static const int EKF_DIAG[6] = {0, 6, 11, 15, 18, 20};
static const int EKF_PHI_ROW[6] = {2, 7, 11, 12, 13, 14};

/* Python's float ** 2: libm's pow, called (a compiler folds pow(x, 2.0) to x * x, which can differ
 * from pow in the last bit) */
static double (*volatile ekf_pow)(double, double) = pow;
static double py_sq(double x) { return ekf_pow(x, 2.0); }

/* Python's float % (the sign of the divisor) */
static double py_mod(double x, double y) {
    double m = fmod(x, y);
    if (m != 0.0) {
        if ((y < 0.0) != (m < 0.0)) m += y;
    } else {
        m = copysign(0.0, y);
    }
    return m;
}

/* _Ops.wrap (scalar) */
static double ekf_wrap(double a) {
    const double pi = 3.141592653589793;
    const double two_pi = 2.0 * 3.141592653589793;
    if (!(-pi <= a && a < pi)) return py_mod(a + pi, two_pi) - pi;
    return a;
}

/* _Ops.sinc (scalar) */
static double ekf_sinc(double x) { return fabs(x) > 1e-4 ? sin(x) / x : 1.0 - x * x / 6.0; }

/* _clip */
static double ekf_clip(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }

/* _Geometry.to_ground */
static void geo_to_ground(const EkfPrm *g, double u, double v, double *w0, double *w1) {
    double un = (u - g->cu) / g->s, vn = (v - g->cv) / g->s;
    double d = 1.0 + g->p1 * un + g->p2 * vn;
    *w0 = (g->l11 * un + g->l12 * vn) / d;
    *w1 = g->l22 * vn / d;
}

/* _Geometry.to_image */
static void geo_to_image(const EkfPrm *g, double w0, double w1, double *u, double *v) {
    double z1 = w1 / g->l22;
    double z0 = (w0 - g->l12 * z1) / g->l11;
    double dd = g->s / (1.0 - g->p1 * z0 - g->p2 * z1);
    *u = g->cu + dd * z0;
    *v = g->cv + dd * z1;
}

/* _Geometry.jacobian */
static void geo_jacobian(const EkfPrm *g, double u, double v, double *j) {
    double s = g->s;
    double un = (u - g->cu) / s, vn = (v - g->cv) / s;
    double ds = (1.0 + g->p1 * un + g->p2 * vn) * s;
    double a0 = 1.0 / g->l11;
    double pz0 = g->p1 * a0;
    double z1 = 1.0 / g->l22;
    double z0 = -g->l12 * z1 / g->l11;
    double pz1 = g->p1 * z0 + g->p2 * z1;
    j[0] = ds * (a0 + un * pz0);
    j[1] = ds * (z0 + un * pz1);
    j[2] = ds * (vn * pz0);
    j[3] = ds * (z1 + vn * pz1);
}

/* _Geometry.ground_direction */
static double geo_ground_direction(const EkfPrm *g, double u, double v, double du, double dv) {
    double s = g->s;
    double un = (u - g->cu) / s, vn = (v - g->cv) / s;
    double d = 1.0 + g->p1 * un + g->p2 * vn;
    double kk = (g->p1 * du + g->p2 * dv) / d;
    double y0 = du - un * kk, y1 = dv - vn * kk;
    return atan2(g->l22 * y1, g->l11 * y0 + g->l12 * y1);
}

/* EkfObserver._piece on floats: x (6) and, unless NULL, P (21) in place */
static void ekf_piece(const EkfPrm *g, double *x, double *P, double nuc, double omc, double a,
                      double tau, int aligned) {
    double u = x[0], v = x[1], phi = x[2], nu = x[3], k = x[4], b = x[5];
    double on = (nuc != 0.0 || omc != 0.0) ? 1.0 : 0.0;
    double al = aligned ? 1.0 : 0.0;
    double nu1 = nu + a * (k * nuc - nu);
    double om = omc + on * b;
    double half = 0.5 * om * tau;
    double mid = phi + half;
    double cm = cos(mid), sm = sin(mid);
    double chord = al * nu1 * tau * ekf_sinc(half);
    double w0, w1, u1, v1;
    geo_to_ground(g, u, v, &w0, &w1);
    geo_to_image(g, w0 + chord * cm, w1 + chord * sm, &u1, &v1);
    x[0] = u1;
    x[1] = v1;
    x[2] = phi + om * tau;
    x[3] = nu1;
    if (P == NULL) return;
    double j[4];
    geo_jacobian(g, u, v, j);
    double jeu = j[0] * cm + j[1] * sm, jev = j[2] * cm + j[3] * sm;
    double jpu = j[1] * cm - j[0] * sm, jpv = j[3] * cm - j[2] * sm;
    double qp = g->qp * tau;
    if (!aligned) { /* position alone: the motion is noise of its size */
        double step2 = py_sq(nu1 * tau) * 0.5 * (py_sq(jeu) + py_sq(jev) + py_sq(jpu) + py_sq(jpv));
        qp += step2;
        jeu = jev = jpu = jpv = 0.0;
    }
    double an = a * nuc;
    double qn = g->sn2 * (an * an) + EKF_SPEED_FLOOR2 * tau;
    double qw = on * g->tn2 * tau * tau;
    predict_cov_c(P, jeu, jev, jpu, jpv, nu1, tau, a, nuc, al * on, qn, qw, qp, g->qk * tau,
                  g->qb * tau, P);
}

/* EkfObserver._propagate through a plan: plan[0] the slot of the command in force afterwards (-1:
 * unchanged), then (slot, a, tau) per piece (slot -1: the command in force). cmds is this robot's
 * column of the (K, R, 2) table: cmds[2 * R * slot + 0/1]. cmd (2) is updated. */
static void ekf_run_plan(const EkfPrm *g, double *x, double *P, double *cmd, const double *plan,
                         int n_plan, const double *cmds, long stride, int aligned) {
    for (int i = 1; i + 2 < n_plan; i += 3) {
        long slot = (long)plan[i];
        double nuc = cmd[0], omc = cmd[1];
        if (slot >= 0) {
            nuc = cmds[stride * slot];
            omc = cmds[stride * slot + 1];
        }
        ekf_piece(g, x, P, nuc, omc, plan[i + 1], plan[i + 2], aligned);
    }
    if (n_plan > 0 && plan[0] >= 0.0) {
        long slot = (long)plan[0];
        cmd[0] = cmds[stride * slot];
        cmd[1] = cmds[stride * slot + 1];
    }
}

/* _set_heading */
static void ekf_set_heading(double *x, double *P, double phi, double var) {
    for (int i = 0; i < 6; i++) P[EKF_PHI_ROW[i]] = 0.0;
    P[11] = var;
    x[2] = phi;
}

/* _sane1 */
static int ekf_sane(const double *x, const double *P) {
    if (!(fabs(x[0]) + fabs(x[1]) <= EKF_MAX_MEASUREMENT_PX && fabs(x[3]) <= EKF_MAX_COMMAND_MPS))
        return 0;
    if (!(-10.0 <= x[2] && x[2] <= 10.0)) return 0;
    for (int i = 0; i < 6; i++) {
        double p = P[EKF_DIAG[i]];
        if (!(0.0 <= p && p <= EKF_MAX_VARIANCE)) return 0;
    }
    double total = 0.0;
    for (int i = 0; i < 21; i++) total += P[i];
    return total - total == 0.0;
}

/* EkfObserver._velocity (scalar) */
static void ekf_velocity(const EkfPrm *g, const double *x, int aligned, double *vu, double *vv) {
    double j[4];
    geo_jacobian(g, x[0], x[1], j);
    double c = cos(x[2]), s = sin(x[2]);
    if (!aligned) {
        *vu = 0.0;
        *vv = 0.0;
        return;
    }
    *vu = x[3] * (j[0] * c + j[1] * s);
    *vv = x[3] * (j[2] * c + j[3] * s);
}

/* EkfObserver._heading1 */
static void ekf_heading(const EkfPrm *g, double *x, double *P, double yh, int *aligned) {
    if (!*aligned) {
        double phi = geo_ground_direction(g, x[0], x[1], cos(yh), sin(yh));
        ekf_set_heading(x, P, phi, 4.0 * g->rh);
        *aligned = 1;
        return;
    }
    double j[4];
    geo_jacobian(g, x[0], x[1], j);
    double c = cos(x[2]), s = sin(x[2]);
    double jeu = j[0] * c + j[1] * s, jev = j[2] * c + j[3] * s;
    double n2 = jeu * jeu + jev * jev;
    if (!(n2 > 0.0)) return;
    double hphi = (j[0] * j[3] - j[1] * j[2]) / n2;
    double innov = ekf_wrap(yh - atan2(jev, jeu));
    double sv = hphi * hphi * P[11] + g->rh;
    if (!(sv > 0.0) || innov * innov / sv > g->gate) return;
    double out[27];
    update_heading_c(P, hphi, 1.0 / sv, innov, out);
    for (int i = 0; i < 6; i++) x[i] = x[i] + out[i];
    for (int i = 0; i < 21; i++) P[i] = out[6 + i];
}

/* EkfObserver.step1 for robot row st (its command column cmds, stride 2 R): fuse (yu, yv, yh)
 * arriving at t, after the pre plan (from the delayed time to the capture); then the post plan
 * (capture to arrival, with latency) and the lead. Writes EKF_NOW and EKF_AHEAD. */
static void ekf_step_one(const EkfPrm *g, double *st, const double *cmds, long stride, double t,
                         double yu, double yv, double yh, const double *pre, int n_pre,
                         const double *post, int n_post) {
    double *x = st + EKF_X, *P = st + EKF_P, *cmd = st + EKF_CMD;
    int tracked = st[EKF_TRACKED] != 0.0, aligned = st[EKF_ALIGNED] != 0.0;
    const int was_tracked = tracked;
    if (n_pre > 0) ekf_run_plan(g, x, P, cmd, pre, n_pre, cmds, stride, aligned);
    int used = 0, gated = 0;
    if (fabs(yu) + fabs(yv) <= EKF_MAX_MEASUREMENT_PX) {
        int restart = !tracked;
        if (tracked) {
            double iu = yu - x[0], iv = yv - x[1];
            double s00 = P[0] + g->r, s01 = P[1], s11 = P[6] + g->r;
            double det = s00 * s11 - s01 * s01;
            if (det > 0.0) {
                double i00 = s11 / det, i01 = -s01 / det, i11 = s00 / det;
                double d2 = iu * iu * i00 + 2.0 * iu * iv * i01 + iv * iv * i11;
                if (d2 <= g->gate) {
                    double out[27];
                    update_position_c(P, i00, i01, i11, iu, iv, out);
                    for (int i = 0; i < 6; i++) x[i] = x[i] + out[i];
                    for (int i = 0; i < 21; i++) P[i] = out[6 + i];
                    st[EKF_MISSES] = 0.0;
                    used = 1;
                } else {
                    st[EKF_MISSES] += 1.0;
                    restart = st[EKF_MISSES] >= g->reacquire;
                    gated = !restart;
                }
            }
        }
        if (restart) { /* _restart1: a new track, heading unknown, the actuator estimates kept */
            double nu = was_tracked ? x[3] : 0.0;
            for (int i = 0; i < 21; i++) {
                if (i < 18) P[i] = g->prior[i];
            }
            x[0] = yu;
            x[1] = yv;
            x[2] = 0.0;
            x[3] = nu;
            aligned = 0;
            st[EKF_ANCHOR] = yu;
            st[EKF_ANCHOR + 1] = yv;
            st[EKF_MISSES] = 0.0;
            used = tracked = 1;
        }
        if (tracked && !aligned) {
            double du = x[0] - st[EKF_ANCHOR], dv = x[1] - st[EKF_ANCHOR + 1];
            if (du * du + dv * dv >= g->align2) {
                double phi = geo_ground_direction(g, x[0], x[1], du, dv);
                if (x[3] < 0.0) phi += 3.141592653589793;
                double var = 4.0 * g->r / (du * du + dv * dv) + 0.0025;
                ekf_set_heading(x, P, phi, var);
                aligned = 1;
            }
        }
    }
    if (tracked && yh - yh == 0.0) ekf_heading(g, x, P, yh, &aligned);
    if (tracked) {
        x[2] = ekf_wrap(x[2]);
        x[4] = ekf_clip(x[4], EKF_SCALE_MIN, EKF_SCALE_MAX);
        x[5] = ekf_clip(x[5], -EKF_MAX_BIAS, EKF_MAX_BIAS);
        if (!ekf_sane(x, P)) tracked = used = aligned = 0;
    }
    if (!tracked) {
        double k = x[4], b = x[5];
        int ok = isfinite(k) && isfinite(b);
        x[0] = x[1] = x[2] = x[3] = 0.0;
        x[4] = ok ? k : 1.0;
        x[5] = ok ? b : 0.0;
        for (int i = 0; i < 21; i++) P[i] = g->prior[i];
    }
    st[EKF_TRACKED] = tracked;
    st[EKF_ALIGNED] = aligned;
    st[EKF_GATED] = gated;
    if (used) st[EKF_LAST_T] = t;
    double xo[6], co[2] = {cmd[0], cmd[1]};
    for (int i = 0; i < 6; i++) xo[i] = x[i];
    if (g->latency > 0.0 && tracked && n_post > 0)
        ekf_run_plan(g, xo, NULL, co, post, n_post, cmds, stride, aligned);
    double vu, vv;
    ekf_velocity(g, xo, aligned, &vu, &vv);
    double *now = st + EKF_NOW, *ahead = st + EKF_AHEAD;
    now[0] = xo[0];
    now[1] = xo[1];
    now[2] = vu;
    now[3] = vv;
    if (g->lead > 0.0) {
        double xa[6];
        for (int i = 0; i < 6; i++) xa[i] = xo[i];
        if (tracked) ekf_piece(g, xa, NULL, co[0], co[1], 0.0, g->lead, aligned);
        double au, av;
        ekf_velocity(g, xa, aligned, &au, &av);
        ahead[0] = xa[0];
        ahead[1] = xa[1];
        ahead[2] = au;
        ahead[3] = av;
    } else {
        for (int i = 0; i < 4; i++) ahead[i] = now[i];
    }
}

#endif
