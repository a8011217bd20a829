/* The flatness control update for one robot (pixelpath/control/_kernel.py): flatness_update1
 * (the curvature-keeping saturation) or, with FlatPrm.project != 0, projected_update1 (the
 * acceleration and the turn rate clipped independently, docs/math.md §12).
 *
 * Operation for operation the Python float form, in its order (only + - * / and comparisons: the
 * same floats bit for bit when compiled without contraction). */
#ifndef PIXELPATH_FLAT_H
#define PIXELPATH_FLAT_H

#include <math.h>

typedef struct {
    double l11, l12, l22, p1, p2, cu, cv, s; /* theta */
    double k0, k1;                           /* gains */
    double vmax, wmax, amax, vmin, vprobe;   /* limits */
    double dt;
    double project; /* != 0: the projection (projected_update1); 0: keep the curvature */
} FlatPrm;
#define FLAT_NP 17

#define FLAT_MAX_POSITION_PX 1e6
#define FLAT_MAX_VELOCITY_PX_S 1e6
#define FLAT_MAX_ACCEL_PX_S2 1e8

/* state (u, v, du, dv), ref (u, v, du, dv, ddu, ddv); out: speed, turn, au, av; flags */
static void flat_update_one(const FlatPrm *c, const double *st, const double *ref, double prev,
                            int probing, int tracked, double *out, int *sat_out,
                            int *invalid_out) {
    const double l11 = c->l11, l12 = c->l12, l22 = c->l22, p1 = c->p1, p2 = c->p2;
    const double cu = c->cu, cv = c->cv, s = c->s, k0 = c->k0, k1 = c->k1;
    const double vmax = c->vmax, wmax = c->wmax, amax = c->amax, vmin = c->vmin;
    const double vprobe = c->vprobe, dt = c->dt;
    const double u = st[0], v = st[1], du = st[2], dv = st[3];
    const double ru = ref[0], rv = ref[1], rdu = ref[2], rdv = ref[3], rau = ref[4], rav = ref[5];
    double x;
    if (prev != prev) prev = 0.0;
    prev = prev < 0.0 ? 0.0 : (prev > vmax ? vmax : prev);
    int usable = fabs(u) + fabs(v) + fabs(ru) + fabs(rv) <= FLAT_MAX_POSITION_PX &&
                 fabs(du) + fabs(dv) + fabs(rdu) + fabs(rdv) <= FLAT_MAX_VELOCITY_PX_S &&
                 fabs(rau) + fabs(rav) <= FLAT_MAX_ACCEL_PX_S2;

    double fu = rau + k1 * (rdu - du) + k0 * (ru - u);
    double fv = rav + k1 * (rdv - dv) + k0 * (rv - v);

    double un = (u - cu) / s;
    double vn = (v - cv) / s;
    double d0 = 1.0 + p1 * un + p2 * vn;
    int sees = d0 > 0.0;
    usable = usable && sees;
    double d = sees ? d0 : 1.0;
    double dun = du / s, dvn = dv / s;
    double kk = (p1 * dun + p2 * dvn) / d;
    double y0 = (dun - un * kk) / d, y1 = (dvn - vn * kk) / d;
    double xi0 = l11 * y0 + l12 * y1, xi1 = l22 * y1;
    double fun = fu / s, fvn = fv / s;
    double kf = (p1 * fun + p2 * fvn) / d;
    double g0 = (fun - un * kf) / d, g1 = (fvn - vn * kf) / d;
    double q0 = l11 * g0 + l12 * g1, q1 = l22 * g1;
    double r = kk;

    double vf = prev > vmin ? prev : (vmin == vmin ? vmin : prev);
    double accel = (xi0 * q0 + xi1 * q1) / vf - 2.0 * r * vf;
    double det_q = l11 * l22 / (d * d * d * s * s);
    double turn = det_q * (du * fv - dv * fu) / (vf * vf);

    double lo;
    if (probing) {
        accel = (vprobe - prev) / dt;
        turn = 0.0;
        lo = 0.0;
    } else {
        lo = vmin;
    }
    int live = tracked && usable && isfinite(accel + turn);
    int invalid = tracked && !live;

    double da = amax * dt;
    double step = accel * dt;
    x = step == step ? step : 0.0;
    double step_c = x < -da ? -da : (x > da ? da : x);
    double sdes = prev + step_c;
    x = prev + da;
    lo = lo < x ? lo : (x == x ? x : lo);
    x = sdes == sdes ? sdes : 0.0;
    double speed = x < lo ? lo : (x > vmax ? vmax : x);
    int over = fabs(turn) > wmax;
    if (c->project != 0.0) {
        x = turn == turn ? turn : 0.0; /* clip(turn, -wmax, wmax): the projection */
        turn = x < -wmax ? -wmax : (x > wmax ? wmax : x);
    } else {
        double kappa = turn / (speed > 1e-300 ? speed : 1e-300);
        if (over) {
            x = prev - da;
            x = x < speed ? x : (speed == speed ? speed : x);
            double floor_ = x > lo ? x : (lo == lo ? lo : x);
            x = fabs(kappa);
            x = wmax / (x > 1e-12 ? x : 1e-12);
            double speed_turn = x > floor_ ? x : (floor_ == floor_ ? floor_ : x);
            speed = speed < speed_turn ? speed : (speed_turn == speed_turn ? speed_turn : speed);
        }
        x = kappa * speed;
        x = x == x ? x : 0.0;
        turn = x < -wmax ? -wmax : (x > wmax ? wmax : x);
    }
    int sat = step != step_c || sdes != speed || over;
    sat = sat && (live && !probing);
    if (!live) {
        x = prev - da;
        speed = invalid ? (x > 0.0 ? x : 0.0) : 0.0;
        turn = 0.0;
    }

    double a_app = (speed - prev) / dt;
    double vs = speed > vmin ? speed : (vmin == vmin ? vmin : speed);
    double z1 = xi0 / l22;
    double z0 = (-xi1 - l12 * z1) / l11;
    double pz = p1 * z0 + p2 * z1;
    double rot_u = d * (z0 + un * pz) * s;
    double rot_v = d * (z1 + vn * pz) * s;
    double gain = a_app / vs + 2.0 * r;
    double au = gain * du + turn * rot_u;
    double av = gain * dv + turn * rot_v;
    if (!(live && isfinite(au + av))) au = av = 0.0;
    out[0] = speed;
    out[1] = turn;
    out[2] = au;
    out[3] = av;
    *sat_out = sat;
    *invalid_out = invalid;
}

#endif
