/* pixelpath._ckernel: the per-robot step's kernels, compiled (docs/architecture.md).
 *
 * The observer (EKF), the path reference (windowed closest point and frame) and the flatness
 * controller, each batched over the robots of a loop: one call per stage per step. Plain CPython
 * API and the buffer protocol (numpy arrays are passed as C-contiguous buffers; no numpy headers
 * at build time). Every kernel is the Python float form's arithmetic in its order (ekf.h, path.h,
 * flat.h); the Python forms stay the reference (tests/test_ckernel.py compares them). */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#include "ekf.h"
#include "flat.h"
#include "path.h"

/* ------------------------------------------------------------------------------------- buffers */
static int need(Py_buffer *b, Py_ssize_t bytes, const char *name) {
    if (b->len < bytes) {
        PyErr_Format(PyExc_ValueError, "_ckernel: %s holds %zd bytes, needs %zd", name, b->len,
                     bytes);
        return 0;
    }
    return 1;
}

#define RELEASE(...)                                                                             \
    do {                                                                                         \
        Py_buffer *bufs_[] = {__VA_ARGS__};                                                      \
        for (size_t i_ = 0; i_ < sizeof(bufs_) / sizeof(bufs_[0]); i_++)                         \
            if (bufs_[i_]->obj != NULL) PyBuffer_Release(bufs_[i_]);                             \
    } while (0)

/* a tuple of floats into a C array (at most cap); returns the count or -1 */
static int floats_of(PyObject *tup, double *out, int cap, const char *name) {
    if (!PyTuple_Check(tup)) {
        PyErr_Format(PyExc_TypeError, "_ckernel: %s must be a tuple of floats", name);
        return -1;
    }
    Py_ssize_t n = PyTuple_GET_SIZE(tup);
    if (n > cap) {
        PyErr_Format(PyExc_ValueError, "_ckernel: %s has %zd items, at most %d", name, n, cap);
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        double v = PyFloat_AsDouble(PyTuple_GET_ITEM(tup, i));
        if (v == -1.0 && PyErr_Occurred()) return -1;
        out[i] = v;
    }
    return (int)n;
}

/* ------------------------------------------------------------------------------------ the EKF */
#define PLAN_CAP 3 * 4096 + 1

static int plan_slots_ok(const double *plan, int n, long k_slots) {
    if (n > 0 && plan[0] >= (double)k_slots) return 0;
    for (int i = 1; i + 2 < n; i += 3)
        if (plan[i] >= (double)k_slots) return 0;
    return 1;
}

static double *plan_pre, *plan_post; /* scratch, allocated at import */

/* ekf_step(prm, S, C, Y, H, t, pre, post): every robot's step; S (R, 44) in place, C (K, R, 2)
 * the command table, Y (R, 2) the measurements, H (R,) the headings (NaN: none) */
static PyObject *py_ekf_step(PyObject *self, PyObject *args) {
    Py_buffer prm = {0}, st = {0}, cmd = {0}, y = {0}, h = {0};
    double t;
    PyObject *pre, *post;
    if (!PyArg_ParseTuple(args, "y*w*y*y*y*dOO", &prm, &st, &cmd, &y, &h, &t, &pre, &post))
        return NULL;
    PyObject *res = NULL;
    Py_ssize_t n = st.len / (Py_ssize_t)(EKF_NS * sizeof(double));
    long k_slots = (long)(cmd.len / (Py_ssize_t)(2 * sizeof(double) * (n > 0 ? n : 1)));
    int n_pre, n_post;
    if (!need(&prm, EKF_NP * sizeof(double), "prm") || !need(&y, 2 * n * sizeof(double), "Y") ||
        !need(&h, n * sizeof(double), "H"))
        goto done;
    if ((n_pre = floats_of(pre, plan_pre, PLAN_CAP, "pre")) < 0) goto done;
    if ((n_post = floats_of(post, plan_post, PLAN_CAP, "post")) < 0) goto done;
    if (!plan_slots_ok(plan_pre, n_pre, k_slots) || !plan_slots_ok(plan_post, n_post, k_slots)) {
        PyErr_SetString(PyExc_ValueError, "_ckernel: a plan names a slot beyond the table");
        goto done;
    }
    {
        const EkfPrm *g = (const EkfPrm *)prm.buf;
        double *s = (double *)st.buf;
        const double *c = (const double *)cmd.buf, *yy = (const double *)y.buf;
        const double *hh = (const double *)h.buf;
        for (Py_ssize_t r = 0; r < n; r++)
            ekf_step_one(g, s + EKF_NS * r, c + 2 * r, 2 * (long)n, t, yy[2 * r], yy[2 * r + 1],
                         hh[r], plan_pre, n_pre, plan_post, n_post);
    }
    res = Py_None;
    Py_INCREF(res);
done:
    RELEASE(&prm, &st, &cmd, &y, &h);
    return res;
}

/* ekf_step1(prm, S, C, yu, yv, yh, t, pre, post) -> (u, v, u_dot, v_dot) then the same lead_s
 * ahead: one robot (R = 1) */
static PyObject *py_ekf_step1(PyObject *self, PyObject *args) {
    Py_buffer prm = {0}, st = {0}, cmd = {0};
    double yu, yv, yh, t;
    PyObject *pre, *post;
    if (!PyArg_ParseTuple(args, "y*w*y*ddddOO", &prm, &st, &cmd, &yu, &yv, &yh, &t, &pre, &post))
        return NULL;
    PyObject *res = NULL;
    long k_slots = (long)(cmd.len / (Py_ssize_t)(2 * sizeof(double)));
    int n_pre, n_post;
    if (!need(&prm, EKF_NP * sizeof(double), "prm") || !need(&st, EKF_NS * sizeof(double), "S"))
        goto done;
    if ((n_pre = floats_of(pre, plan_pre, PLAN_CAP, "pre")) < 0) goto done;
    if ((n_post = floats_of(post, plan_post, PLAN_CAP, "post")) < 0) goto done;
    if (!plan_slots_ok(plan_pre, n_pre, k_slots) || !plan_slots_ok(plan_post, n_post, k_slots)) {
        PyErr_SetString(PyExc_ValueError, "_ckernel: a plan names a slot beyond the table");
        goto done;
    }
    {
        double *s = (double *)st.buf;
        ekf_step_one((const EkfPrm *)prm.buf, s, (const double *)cmd.buf, 2, t, yu, yv, yh,
                     plan_pre, n_pre, plan_post, n_post);
        double *o = s + EKF_NOW;
        res = Py_BuildValue("(dddddddd)", o[0], o[1], o[2], o[3], o[4], o[5], o[6], o[7]);
    }
done:
    RELEASE(&prm, &st, &cmd);
    return res;
}

/* ekf_correct(S, speed, turn, out_speed, out_turn): (speed / k, turn - b), a stop sent as it is */
static PyObject *py_ekf_correct(PyObject *self, PyObject *args) {
    Py_buffer st = {0}, sp = {0}, tu = {0}, os = {0}, ot = {0};
    if (!PyArg_ParseTuple(args, "y*y*y*w*w*", &st, &sp, &tu, &os, &ot)) return NULL;
    PyObject *res = NULL;
    Py_ssize_t n = st.len / (Py_ssize_t)(EKF_NS * sizeof(double));
    Py_ssize_t bytes = n * (Py_ssize_t)sizeof(double);
    if (!need(&sp, bytes, "speed") || !need(&tu, bytes, "turn") || !need(&os, bytes, "out") ||
        !need(&ot, bytes, "out"))
        goto done;
    {
        const double *s = (const double *)st.buf, *a = (const double *)sp.buf;
        const double *w = (const double *)tu.buf;
        double *oa = (double *)os.buf, *ow = (double *)ot.buf;
        for (Py_ssize_t r = 0; r < n; r++) {
            const double *x = s + EKF_NS * r;
            int stop = a[r] == 0.0 && w[r] == 0.0;
            oa[r] = stop ? 0.0 : a[r] / x[4];
            ow[r] = stop ? 0.0 : w[r] - x[5];
        }
    }
    res = Py_None;
    Py_INCREF(res);
done:
    RELEASE(&st, &sp, &tu, &os, &ot);
    return res;
}

/* --------------------------------------------------------------------------- the flatness law */
/* flat_step(prm, pos, vel, rpos, rvel, racc, prev, probe_left, tracked, probe_duration,
 *           out_speed, out_turn, out_accel, out_sat, out_probing, out_invalid, out_probe_left):
 * FlatnessController.step for R robots: the probe timers (started, ticked, re-armed) and the law,
 * robot by robot as FlatnessController.step1 does them */
static PyObject *py_flat_step(PyObject *self, PyObject *args) {
    Py_buffer prm = {0}, pos = {0}, vel = {0}, rp = {0}, rv = {0}, ra = {0}, prev = {0},
              lf = {0}, trk = {0}, os = {0}, ot = {0}, oa = {0}, osat = {0}, opr = {0},
              oinv = {0}, olf = {0};
    double duration;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*y*y*y*dw*w*w*w*w*w*w*", &prm, &pos, &vel, &rp, &rv,
                          &ra, &prev, &lf, &trk, &duration, &os, &ot, &oa, &osat, &opr, &oinv,
                          &olf))
        return NULL;
    PyObject *res = NULL;
    Py_ssize_t n = prev.len / (Py_ssize_t)sizeof(double);
    Py_ssize_t b1 = n * (Py_ssize_t)sizeof(double), b2 = 2 * b1;
    if (!need(&prm, FLAT_NP * sizeof(double), "prm") || !need(&pos, b2, "pos") ||
        !need(&vel, b2, "vel") || !need(&rp, b2, "rpos") || !need(&rv, b2, "rvel") ||
        !need(&ra, b2, "racc") || !need(&lf, b1, "probe_left") || !need(&trk, n, "tracked") ||
        !need(&os, b1, "out_speed") || !need(&ot, b1, "out_turn") ||
        !need(&oa, b2, "out_accel") || !need(&osat, n, "out_sat") ||
        !need(&opr, n, "out_probing") || !need(&oinv, n, "out_inv") ||
        !need(&olf, b1, "out_probe_left"))
        goto done;
    {
        const FlatPrm *c = (const FlatPrm *)prm.buf;
        const double *p = pos.buf, *v = vel.buf, *rpp = rp.buf, *rvv = rv.buf, *raa = ra.buf;
        const double *pr = prev.buf, *left_in = lf.buf;
        const unsigned char *tk = trk.buf;
        double *s_out = os.buf, *t_out = ot.buf, *a_out = oa.buf, *left_out = olf.buf;
        unsigned char *sat_out = osat.buf, *probe_out = opr.buf, *inv_out = oinv.buf;
        const double dt = c->dt;
        for (Py_ssize_t r = 0; r < n; r++) {
            int tracked = tk[r] != 0;
            double left = left_in[r];
            if (tracked && left != left) left = duration; /* not started: start the probe */
            int probing = tracked && left > 0.5 * dt;
            double state[4] = {p[2 * r], p[2 * r + 1], v[2 * r], v[2 * r + 1]};
            double ref[6] = {rpp[2 * r], rpp[2 * r + 1], rvv[2 * r],
                             rvv[2 * r + 1], raa[2 * r], raa[2 * r + 1]};
            double out[4];
            int sat, inv;
            flat_update_one(c, state, ref, pr[r], probing, tracked, out, &sat, &inv);
            if (tracked) left -= dt;
            if (inv) {
                left = NAN;
                probing = 0;
            }
            s_out[r] = out[0];
            t_out[r] = out[1];
            a_out[2 * r] = out[2];
            a_out[2 * r + 1] = out[3];
            sat_out[r] = (unsigned char)sat;
            probe_out[r] = (unsigned char)probing;
            inv_out[r] = (unsigned char)inv;
            left_out[r] = left;
        }
    }
    res = Py_None;
    Py_INCREF(res);
done:
    RELEASE(&prm, &pos, &vel, &rp, &rv, &ra, &prev, &lf, &trk, &os, &ot, &oa, &osat, &opr, &oinv,
            &olf);
    return res;
}

/* flat_update1(prm, state, ref, prev, probing, tracked) -> (speed, turn, au, av, sat, invalid) */
static PyObject *py_flat_update1(PyObject *self, PyObject *args) {
    Py_buffer prm = {0};
    PyObject *st_t, *ref_t;
    double prev;
    int probing, tracked;
    if (!PyArg_ParseTuple(args, "y*OOdpp", &prm, &st_t, &ref_t, &prev, &probing, &tracked))
        return NULL;
    PyObject *res = NULL;
    double st[4], ref[16], out[4];
    int sat, inv;
    if (!need(&prm, FLAT_NP * sizeof(double), "prm")) goto done;
    if (floats_of(st_t, st, 4, "state") != 4) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "_ckernel: state needs 4 floats");
        goto done;
    }
    if (!PyTuple_Check(ref_t) || PyTuple_GET_SIZE(ref_t) < 6) {
        PyErr_SetString(PyExc_ValueError, "_ckernel: ref needs at least 6 floats");
        goto done;
    }
    for (int i = 0; i < 6; i++) {
        ref[i] = PyFloat_AsDouble(PyTuple_GET_ITEM(ref_t, i));
        if (ref[i] == -1.0 && PyErr_Occurred()) goto done;
    }
    flat_update_one((const FlatPrm *)prm.buf, st, ref, prev, probing, tracked, out, &sat, &inv);
    res = Py_BuildValue("(ddddNN)", out[0], out[1], out[2], out[3], PyBool_FromLong(sat),
                        PyBool_FromLong(inv));
done:
    RELEASE(&prm);
    return res;
}

/* ------------------------------------------------------------------------------ the path frame */
static int path_data(PathData *pd, Py_buffer *closest, Py_buffer *frame, Py_buffer *bounds,
                     Py_buffer *gl) {
    Py_ssize_t n_seg = closest->len / (Py_ssize_t)(PATH_NC * sizeof(double));
    if (!need(frame, n_seg * PATH_NF * (Py_ssize_t)sizeof(double), "frame") ||
        !need(bounds, 2 * n_seg * (Py_ssize_t)sizeof(double), "bounds") ||
        !need(gl, 33 * sizeof(double), "gl"))
        return 0;
    pd->closest = closest->buf;
    pd->frame = frame->buf;
    pd->s_end = (const double *)bounds->buf;
    pd->s0 = (const double *)bounds->buf + n_seg;
    pd->gl = gl->buf;
    pd->half_sqrt3 = ((const double *)gl->buf)[32];
    return 1;
}

static PyObject *frame_tuple(const double *o) {
    return Py_BuildValue("(dddddddddddN)", o[0], o[1], o[2], o[3], o[4], o[5], o[6], o[7], o[8],
                         o[9], o[10], PyBool_FromLong(o[11] != 0.0));
}

/* path_advance1(closest, frame, bounds, gl, opt, start, sent, s_max, length, s_prev, first, u, v)
 * -> (frame tuple of 12, first, s); the frame None at a cusp */
static PyObject *py_path_advance1(PyObject *self, PyObject *args) {
    Py_buffer cl = {0}, fr = {0}, bd = {0}, gl = {0}, op = {0};
    Py_ssize_t start, sent, first;
    double s_max, length, s_prev, qu, qv;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*nnddd" "ndd", &cl, &fr, &bd, &gl, &op, &start, &sent,
                          &s_max, &length, &s_prev, &first, &qu, &qv))
        return NULL;
    PyObject *res = NULL;
    PathData pd;
    if (!path_data(&pd, &cl, &fr, &bd, &gl) || !need(&op, 7 * sizeof(double), "opt")) goto done;
    if (start < 0 || sent < start || sent >= (Py_ssize_t)(bd.len / (2 * sizeof(double)))) {
        PyErr_SetString(PyExc_ValueError, "_ckernel: segment range outside the path set");
        goto done;
    }
    {
        double out[12];
        long f = (long)first;
        if (path_advance(&pd, (const PathOpt *)op.buf, s_max, length, (long)start, (long)sent,
                         s_prev, &f, qu, qv, out) != 0) {
            Py_INCREF(Py_None);
            res = Py_BuildValue("(Nld)", Py_None, f, out[6]);
        } else {
            res = Py_BuildValue("(Nld)", frame_tuple(out), f, out[6]);
        }
    }
done:
    RELEASE(&cl, &fr, &bd, &gl, &op);
    return res;
}

/* path_step(closest, frame, bounds, gl, opt, start, sent, s_max, length, s, first, u, v, out)
 * R robots (each its own segment range): opt (R, 7), start/sent/first (R,) intp, s_max/length/s
 * (R,) float; s and first are advanced in place; out (12, R) the frames (done as 0/1). Returns
 * the number of robots at a cusp (their rows are inf/NaN, as in the array form). */
static PyObject *py_path_step(PyObject *self, PyObject *args) {
    Py_buffer cl = {0}, fr = {0}, bd = {0}, gl = {0}, op = {0}, bs = {0}, be = {0}, sm = {0},
              ln = {0}, sp = {0}, fi = {0}, qu = {0}, qv = {0}, out = {0};
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*y*y*y*w*w*y*y*w*", &cl, &fr, &bd, &gl, &op, &bs, &be,
                          &sm, &ln, &sp, &fi, &qu, &qv, &out))
        return NULL;
    PyObject *res = NULL;
    PathData pd;
    Py_ssize_t n = sp.len / (Py_ssize_t)sizeof(double);
    Py_ssize_t b1 = n * (Py_ssize_t)sizeof(double);
    Py_ssize_t n_bounds = bd.len / (Py_ssize_t)(2 * sizeof(double));
    if (!path_data(&pd, &cl, &fr, &bd, &gl) || !need(&op, 7 * b1, "opt") ||
        !need(&bs, n * sizeof(Py_ssize_t), "start") || !need(&be, n * sizeof(Py_ssize_t), "sent") ||
        !need(&sm, b1, "s_max") || !need(&ln, b1, "length") ||
        !need(&fi, n * sizeof(Py_ssize_t), "first") || !need(&qu, b1, "u") || !need(&qv, b1, "v") ||
        !need(&out, 12 * b1, "out"))
        goto done;
    {
        const Py_ssize_t *st = bs.buf, *se = be.buf;
        Py_ssize_t *first = fi.buf;
        const double *opt = op.buf, *smax = sm.buf, *len = ln.buf, *u = qu.buf, *v = qv.buf;
        double *s = sp.buf, *o = out.buf;
        long cusps = 0;
        for (Py_ssize_t r = 0; r < n; r++) {
            if (st[r] < 0 || se[r] < st[r] || se[r] >= n_bounds) {
                PyErr_SetString(PyExc_ValueError, "_ckernel: segment range outside the path set");
                goto done;
            }
        }
        for (Py_ssize_t r = 0; r < n; r++) {
            double f12[12];
            long f = (long)first[r];
            if (path_advance(&pd, (const PathOpt *)(opt + 7 * r), smax[r], len[r], (long)st[r],
                             (long)se[r], s[r], &f, u[r], v[r], f12) != 0) {
                /* a cusp: the array form's division by |c'| = 0 (path_frame wrote nothing) */
                cusps++;
                for (int k = 0; k < 12; k++)
                    if (k != 6) f12[k] = NAN;
            }
            first[r] = f;
            s[r] = f12[6];
            for (int k = 0; k < 12; k++) o[k * n + r] = f12[k];
        }
        res = PyLong_FromLong(cusps);
    }
done:
    RELEASE(&cl, &fr, &bd, &gl, &op, &bs, &be, &sm, &ln, &sp, &fi, &qu, &qv, &out);
    return res;
}

/* profile_retime(speed_sq, step, last, has, cruise, end_sq, two_decel, rows, out): the robots'
 * speed profiles applied to a batch of frames out (12, n) in place (BatchFollower._retime:
 * ProfileTable.at, the stopping ramp, timing.retime); rows (n,) the robots' rows of the table */
static PyObject *py_profile_retime(PyObject *self, PyObject *args) {
    Py_buffer sq = {0}, stp = {0}, lst = {0}, has = {0}, cr = {0}, es = {0}, td = {0}, rw = {0},
              out = {0};
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*y*y*w*", &sq, &stp, &lst, &has, &cr, &es, &td, &rw,
                          &out))
        return NULL;
    PyObject *res = NULL;
    Py_ssize_t n_rows = stp.len / (Py_ssize_t)sizeof(double);
    Py_ssize_t n = rw.len / (Py_ssize_t)sizeof(Py_ssize_t);
    Py_ssize_t n_max = n_rows > 0 ? sq.len / (Py_ssize_t)sizeof(double) / n_rows : 0;
    Py_ssize_t r1 = n_rows * (Py_ssize_t)sizeof(double);
    if (!need(&lst, n_rows * sizeof(Py_ssize_t), "last") || !need(&has, n_rows, "has") ||
        !need(&cr, r1, "cruise") || !need(&es, r1, "end_sq") || !need(&td, r1, "two_decel") ||
        !need(&out, 12 * n * (Py_ssize_t)sizeof(double), "out"))
        goto done;
    {
        const double *w_sq = sq.buf, *step = stp.buf, *cruise = cr.buf, *end_sq = es.buf;
        const double *two_decel = td.buf;
        const Py_ssize_t *last = lst.buf, *rows = rw.buf;
        const unsigned char *hv = has.buf;
        double *o = out.buf;
        for (Py_ssize_t k = 0; k < n; k++) {
            Py_ssize_t r = rows[k];
            if (r < 0 || r >= n_rows || last[r] < 1 || last[r] >= n_max) {
                PyErr_SetString(PyExc_ValueError, "_ckernel: a row outside the profile table");
                goto done;
            }
        }
        for (Py_ssize_t k = 0; k < n; k++) {
            Py_ssize_t r = rows[k];
            double arc = o[7 * n + k], rem = o[8 * n + k];
            double tu = o[9 * n + k], tv = o[10 * n + k];
            /* ProfileTable.at */
            double lastf = (double)last[r];
            double x = (isfinite(arc) ? arc : 0.0) / step[r];
            x = x < 0.0 ? 0.0 : (x > lastf ? lastf : x); /* np.clip (x is not NaN here) */
            Py_ssize_t i = (Py_ssize_t)x;
            if (i > last[r] - 1) i = last[r] - 1;
            const double *row = w_sq + n_max * r;
            double w0 = row[i], w1 = row[i + 1];
            double w = w0 + (x - (double)i) * (w1 - w0);
            double vp = hv[r] ? sqrt(w) : INFINITY;
            double dvp = (w1 - w0) / (2.0 * step[r]);
            /* the follower's own speed: the stopping ramp under the cruise */
            double ramp = sqrt(end_sq[r] + two_decel[r] * (rem > 0.0 ? rem : 0.0));
            double vk = ramp < cruise[r] ? ramp : cruise[r]; /* np.minimum (NaN-free here) */
            if (isnan(ramp) || isnan(cruise[r])) vk = NAN;
            /* timing.retime */
            int slower = vp < vk;
            double v = slower ? vp : vk;
            double ratio = vk > 0.0 ? v / vk : 1.0;
            double au = o[4 * n + k], av = o[5 * n + k];
            double along = au * tu + av * tv;
            double nu = au - along * tu, nv = av - along * tv;
            double new_along = slower ? dvp : along;
            double r2 = ratio * ratio;
            o[2 * n + k] = o[2 * n + k] * ratio;
            o[3 * n + k] = o[3 * n + k] * ratio;
            o[4 * n + k] = nu * r2 + tu * new_along;
            o[5 * n + k] = nv * r2 + tv * new_along;
        }
    }
    res = Py_None;
    Py_INCREF(res);
done:
    RELEASE(&sq, &stp, &lst, &has, &cr, &es, &td, &rw, &out);
    return res;
}

/* ekf_push(C, slot, speed, turn): the command sent into slot of the table (K, R, 2); a robot's
 * non-finite or absurd command is read as a stop (EkfObserver.push_command) */
static PyObject *py_ekf_push(PyObject *self, PyObject *args) {
    Py_buffer cmd = {0}, sp = {0}, tu = {0};
    Py_ssize_t slot;
    if (!PyArg_ParseTuple(args, "w*ny*y*", &cmd, &slot, &sp, &tu)) return NULL;
    PyObject *res = NULL;
    Py_ssize_t n = sp.len / (Py_ssize_t)sizeof(double);
    if (!need(&tu, n * sizeof(double), "turn") ||
        !need(&cmd, 2 * n * (slot + 1) * (Py_ssize_t)sizeof(double), "C") || slot < 0) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "_ckernel: bad slot");
        goto done;
    }
    {
        const double *s = sp.buf, *w = tu.buf;
        double *c = (double *)cmd.buf + 2 * n * slot;
        for (Py_ssize_t r = 0; r < n; r++) {
            int ok = fabs(s[r]) <= EKF_MAX_COMMAND_MPS && fabs(w[r]) <= 1000.0;
            c[2 * r] = ok ? s[r] : 0.0;
            c[2 * r + 1] = ok ? w[r] : 0.0;
        }
    }
    res = Py_None;
    Py_INCREF(res);
done:
    RELEASE(&cmd, &sp, &tu);
    return res;
}

/* numpy's maximum/minimum (a NaN argument gives NaN) */
static double np_maximum(double a, double b) { return (a >= b || isnan(a)) ? a : b; }
static double np_minimum(double a, double b) { return (a <= b || isnan(a)) ? a : b; }

/* sup_check(speed, turn, prev, step, vmax, wmax, blocked, out_speed, out_turn, clamped, halted,
 * clamp_count, halt_count) -> the number of non-finite commands (Supervisor.check's clamp) */
static PyObject *py_sup_check(PyObject *self, PyObject *args) {
    Py_buffer sp = {0}, tu = {0}, pv = {0}, st = {0}, vm = {0}, wm = {0}, bl = {0}, os = {0},
              ot = {0}, oc = {0}, oh = {0}, cc = {0}, hc = {0};
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*y*w*w*w*w*w*w*", &sp, &tu, &pv, &st, &vm, &wm, &bl,
                          &os, &ot, &oc, &oh, &cc, &hc))
        return NULL;
    PyObject *res = NULL;
    Py_ssize_t n = sp.len / (Py_ssize_t)sizeof(double);
    Py_ssize_t b1 = n * (Py_ssize_t)sizeof(double);
    if (!need(&tu, b1, "turn") || !need(&pv, b1, "prev") || !need(&st, b1, "step") ||
        !need(&vm, b1, "vmax") || !need(&wm, b1, "wmax") || !need(&bl, n, "blocked") ||
        !need(&os, b1, "out_speed") || !need(&ot, b1, "out_turn") || !need(&oc, n, "clamped") ||
        !need(&oh, n, "halted") || !need(&cc, n * sizeof(long long), "clamp_count") ||
        !need(&hc, n * sizeof(long long), "halt_count"))
        goto done;
    {
        const double *speed = sp.buf, *turn = tu.buf, *prev = pv.buf, *step = st.buf;
        const double *vmax = vm.buf, *wmax = wm.buf;
        const unsigned char *blocked = bl.buf;
        double *out_s = os.buf, *out_w = ot.buf;
        unsigned char *clamped = oc.buf, *halted = oh.buf;
        long long *ccount = cc.buf, *hcount = hc.buf;
        long bad_count = 0;
        for (Py_ssize_t r = 0; r < n; r++) {
            double a = speed[r], w0 = turn[r];
            int bad = !(isfinite(a) && isfinite(w0));
            bad_count += bad;
            int halt = blocked[r] != 0 || bad;
            double lo = np_maximum(prev[r] - step[r], 0.0);
            double hi = np_minimum(prev[r] + step[r], vmax[r]);
            double s = a >= lo ? a : lo;
            s = s <= hi ? s : hi;
            double wmin = -wmax[r];
            double w = w0 >= wmin ? w0 : wmin;
            w = w <= wmax[r] ? w : wmax[r];
            int stop = a == 0.0 && w0 == 0.0;
            if (stop) s = 0.0;
            int clamp = !halt && !stop && (s != a || w != w0);
            if (halt) s = w = 0.0;
            out_s[r] = s;
            out_w[r] = w;
            clamped[r] = (unsigned char)clamp;
            halted[r] = (unsigned char)halt;
            ccount[r] += clamp;
            hcount[r] += halt;
        }
        res = PyLong_FromLong(bad_count);
    }
done:
    RELEASE(&sp, &tu, &pv, &st, &vm, &wm, &bl, &os, &ot, &oc, &oh, &cc, &hc);
    return res;
}

/* ------------------------------------------------------------------------------------- module */
static PyObject *py_layout(PyObject *self, PyObject *noargs) {
    return Py_BuildValue("{s:i,s:i,s:i,s:d,s:d,s:d,s:d,s:d,s:d}", "ekf_ns", EKF_NS, "ekf_np",
                         EKF_NP, "flat_np", FLAT_NP, "ekf_max_measurement_px",
                         EKF_MAX_MEASUREMENT_PX, "ekf_max_command_mps", EKF_MAX_COMMAND_MPS,
                         "ekf_max_variance", EKF_MAX_VARIANCE, "flat_max_position_px",
                         FLAT_MAX_POSITION_PX, "flat_max_velocity_px_s", FLAT_MAX_VELOCITY_PX_S,
                         "flat_max_accel_px_s2", FLAT_MAX_ACCEL_PX_S2);
}

static PyMethodDef methods[] = {
    {"ekf_step", py_ekf_step, METH_VARARGS, "The EKF's step for every robot (ekf.h)."},
    {"ekf_step1", py_ekf_step1, METH_VARARGS, "The EKF's step for one robot (ekf.h)."},
    {"ekf_correct", py_ekf_correct, METH_VARARGS, "EkfObserver.correct for every robot."},
    {"flat_step", py_flat_step, METH_VARARGS, "FlatnessController.step for every robot."},
    {"flat_update1", py_flat_update1, METH_VARARGS,
     "projected_update1 or flatness_update1 for one robot (flat.h)."},
    {"path_advance1", py_path_advance1, METH_VARARGS, "PathFollower.advance1 (path.h)."},
    {"path_step", py_path_step, METH_VARARGS, "The batched follower's step (path.h)."},
    {"profile_retime", py_profile_retime, METH_VARARGS, "BatchFollower._retime (in place)."},
    {"ekf_push", py_ekf_push, METH_VARARGS, "EkfObserver.push_command into the table."},
    {"sup_check", py_sup_check, METH_VARARGS, "Supervisor.check's clamp for every robot."},
    {"layout", py_layout, METH_NOARGS, "The kernels' layouts and constants (for the tests)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_ckernel",
                                    "pixelpath's compiled per-robot step kernels.", -1, methods};

PyMODINIT_FUNC PyInit__ckernel(void) {
    plan_pre = PyMem_RawMalloc(sizeof(double) * (PLAN_CAP));
    plan_post = PyMem_RawMalloc(sizeof(double) * (PLAN_CAP));
    if (plan_pre == NULL || plan_post == NULL) return PyErr_NoMemory();
    return PyModule_Create(&module);
}
