/*
 * pumactl.controllers._task_kernel: the batched torque laws' per-run work in C
 * (batched_laws.py, nominal_batch.py): osc's damped inverse, osc's and cpd's flange
 * Jacobian, pose and twist errors and J-dot q-dot, dob's C(q, qd)^T qd, pbc's C(q, qd) w,
 * smc's and dob's steps, and the Slotine-Li regressor of the adaptive laws.
 *
 * NumPy's batched linear algebra on (n, 6, 6) costs ~4-10 us a matrix (gufunc loops that
 * copy each matrix to Fortran order and query LAPACK workspaces), and the pose error is
 * ~15 NumPy calls on (n, 3) arrays; the same work here is ~0.5-4 us a run.
 * The numbers are those of the NumPy forms up to round-off (not bit for bit: another
 * algorithm), tests/test_batched_laws.py compares them (<= 1e-12 on the matrices) and the
 * laws' runs (batched = per-run <= 1e-10 rad).  Each run's numbers depend on its own inputs
 * only (no blocking across runs).  The calls release the GIL while they compute (damped_solve
 * and slotine_li from n >= 8 runs; the buffers are the caller's, held exported for the
 * call), so the two parts of a lockstep batch overlap on two cores.
 *
 * damped_solve(j, a, out, sigma, damping[, v]):  out_i = D(J_i) a_i for n runs, with D the
 *   damped inverse of taskspace.damped_inverse: with J = U S V^T, D = V diag(s/(s^2 +
 *   lam^2)) U^T, lam^2 = damping^2 (1 - (s/sigma)^2) for s < sigma, else 0.
 *   j: (n, 6, 6), a: (n, 6), out: (n, 6); C-contiguous float64.
 *   Where the Frobenius norm of J^-1 (Gauss-Jordan with partial pivoting) bounds every
 *   singular value above sigma (s_min >= 1/|J^-1|_F), D = J^-1 and out = J^-1 a (as
 *   damped_inverse_batch's LU path).  Otherwise a one-sided Jacobi SVD (Hestenes): plane
 *   rotations from the right make the columns of B = J V orthogonal, so B = U S and
 *   D a = V diag(1/(s^2 + lam^2)) B^T a, s^2 = |B_k|^2 (a zero column adds nothing, as
 *   s/(s^2 + lam^2) = 0 at s = 0) -- J itself, not J^T J, so no accuracy is lost to
 *   squaring.  A run whose J or a is not finite gets NaN.
 *   v (n, 6, 6), optional, read and written: a warm start per run.  The SVD starts from
 *   B = J V (V re-orthonormalised by modified Gram-Schmidt; the identity where it is no
 *   rotation) and writes its final V back: at one control step from the last, J has barely
 *   moved and the sweeps drop from ~6 to ~2; the result is the same SVD (converged to the
 *   same tolerance), so the same D up to round-off.
 *   hint (n,), optional, read and written: see damped_solve_one (a run whose last SVD had a
 *   singular value under sigma/2 goes to the SVD without the Gauss-Jordan try).
 *
 * rotvec(r, out, wide):  the rotation vectors of n rotation matrices r (n, 3, 3) into out
 *   (n, 3), as batched_laws.rotation_vectors: theta/(2 sin theta) (r32 - r23, r13 - r31,
 *   r21 - r12), theta = atan2(sin, cos), 1 + theta^2/6 where sin < 1e-8; wide (n,) float64
 *   gets 1.0 where cos theta < 0 (angles past 90 degrees, where this form loses accuracy:
 *   the caller redoes those rows with SciPy), else 0.0.
 *
 * task_terms(axis, anchor, site_pos, site_mat, qd, p_d, r_d, xd_d, upto, j, e, de, wide):
 *   osc's and cpd's per-run terms (taskspace.pose_and_twist_errors): the flange Jacobian
 *   j_i = [a_k x (p_s - p_k); a_k] (column k; times upto_k, 0 past the flange's link), the
 *   pose error e = [p_d - p; rotvec(R_d R^T)] and the twist error de = xd_d - J qd.
 *   axis, anchor: (n, 6, 3) joint axes and anchors; site_pos (n, 3), site_mat (n, 9): the
 *   flange's pose; qd (n, 6); the reference's p_d (3 or n*3), r_d (9 or n*9), xd_d (6 or
 *   n*6): one for all runs, or one per run; upto (6,); out j (n, 6, 6), e (n, 6), de (n, 6),
 *   wide (n,) as rotvec's.
 *
 * jdot_qd(site_pos, qd, cvel, cdof_dot, origin, upto, out):  J-dot(q, qd) qd (n, 6) of the
 *   flange, as SerialChain.jacobian_dot_qd: A = sum_k cdof_dot_k qd_k upto_k, r = p_s -
 *   origin, (w, v) = cvel: [A_v + A_w x r + w x (v + w x r); A_w].  site_pos (n, 3), qd
 *   (n, 6), cvel (n, 6) of the flange's body, cdof_dot (n, 6, 6), origin (n, 3).
 *
 * osc_torque(axis, anchor, site_xpos, site_xmat, qd, cvel, cdof_dot, subtree_com, p_d, r_d,
 *            xd_d, xdd_d, upto, kp, kv, m, bias, out, wide, sigma, damping, v, hint, site,
 *            body, root):  osc's whole per-run step in one call: task_terms' J, e, de and
 *   jdot_qd's J-dot qd (of site `site`, its body `body` and the root `root` whose
 *   subtree_com is the com-based origin; the fields whole: site_xpos (n, nsite, 3),
 *   site_xmat (n, nsite, 9), cvel (n, nb, 6), subtree_com (n, nb, 3)), then
 *   a = ((xdd_d + kv de) + kp e) - J-dot qd (the NumPy form's operations in its order),
 *   x = D(J) a as damped_solve (v: the warm start, and hint, both required) and
 *   out = M x + bias (m (n,
 *   36), bias (n, 6)).  p_d, r_d, xd_d, xdd_d: one for all runs or one per run; kp, kv
 *   (n, 6).  wide as task_terms': a row with an angle past 90 degrees has the wrong e
 *   (the caller redoes the step on its other path; V does not depend on a, so its warm
 *   start stays valid).
 *
 * smc_torque(q, qd, q_d, qd_d, qdd_d, lam, k, phi, m, bias, s, out):  smc's step per run:
 *   s = lam (q_d - q) + (qd_d - qd), out = M (sat(s / phi) k + lam (qd_d - qd) + qdd_d) +
 *   bias, sat clipping to [-1, 1] as np.maximum/np.minimum (NaN kept): the batched form's
 *   elementwise operations in its order (the same bits), M x + bias as inverse's up to
 *   round-off.  q_d, qd_d, qdd_d: one for all runs or one per run; the rest (n, 6), m
 *   (n, 36).
 *
 * dob_torque(q, qd, q_d, qd_d, qdd_d, kp, kv, k_o, m, bias, ctqd, g, applied, p0, integral,
 *            d_hat, beta, out, first, use_applied, dt):  dob's step per run, the batched
 *   form's operations in its order (the elementwise ones the same bits; M qd and M x summed
 *   in another order than einsum's): p = M qd, beta_now = ctqd - g; at the first step
 *   p0 = p, else with use_applied integral += (((applied + beta) + d_hat) dt) (beta the last
 *   step's); d_hat = k_o ((p - p0) - integral); out = M (((q_d - q) kp + (qd_d - qd) kv) +
 *   qdd_d) + bias - d_hat; then beta = beta_now with use_applied, else integral += (((out +
 *   beta_now) + d_hat) dt).  p0, integral, d_hat, beta (n, 6) read and written; q_d, qd_d,
 *   qdd_d one for all runs or one per run.
 *
 * coriolis(cinert, cdof, qd, w, link, out):  C(q, qd) w (n, 6), Christoffel C, by the
 *   polarisation NominalBatch.coriolis uses, 1/4 [Q(qd + w) - Q(qd - w)], Q(u) = C(q, u) u
 *   the velocity terms of the recursive Newton-Euler pass MuJoCo's mj_rne makes (its com-based
 *   frame, no gravity, qacc = 0): per joint j, V_j = V_{j-1} + cdof_j u_j, cdof_dot_j =
 *   V_{j-1} xm cdof_j, A_j = A_{j-1} + cdof_dot_j u_j, the force of the bodies moving with
 *   it F_j = I_j A_j + V_j x* (I_j V_j) (I_j: the sum of their cinert), and Q_i = cdof_i .
 *   sum_{j >= i} F_j.  cinert (n, nb, 10) of every body, cdof (n, 6, 6), qd and w (n, 6),
 *   link (nb,) as coriolis_t_qd's.  The same numbers as the bias evaluations up to
 *   round-off (another order of the same sums).
 *
 * coriolis_t_qd(cinert, cvel, cdof_dot, link, out):  C(q, qd)^T qd (n, 6) of a serial
 *   chain, as SerialChain.coriolis_t_qd: (C^T qd)_i = cdof_dot_i . H_i, H_i = sum of
 *   I_b v_b over the bodies b with link_b >= i (the spatial momentum distal to joint i;
 *   I_b v_b as MuJoCo's mju_mulInertVec of the com-based inertia and velocity).
 *   cinert (n, nb, 10), cvel (n, nb, 6): every body of the model; cdof_dot (n, 6, 6);
 *   link (nb,): the joint each body moves with, -1 for a body that does not move.
 *   H_i is summed from the last joint back (H_i = H_{i+1} + the bodies of link i): the
 *   NumPy form's sum in another order, so the same numbers up to round-off.
 *
 * slotine_li(axis, anchor, origin, rot, qd, qr_d, qr_dd, gravity, out):  the Slotine-Li
 *   regressor Y(q, qd, qr_d, qr_dd) (n, 6, 60) of regressor.py (Pinocchio's parameters,
 *   10 per link: m, m c, the inertia about the link frame's origin, in that frame; no
 *   armature) as its slotine_li_many takes it, 1/4 [Y^{2g}(q, qd + qr_d, 2 qr_dd) -
 *   Y^{-2g}(q, qd - qr_d, -2 qr_dd)], each Y a recursive Newton-Euler forward pass (see
 *   rnea_phi) and Pinocchio's body regressor per link.  axis, anchor (n, 6, 3): the joints'
 *   world axes and anchors; origin (n, 6, 3), rot (n, 6, 9): the link frames (the joints'
 *   bodies, hinges at their origins: origin = anchor); gravity (3,) [m/s^2].
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#include "_buffer.h"

#define GIL_FREE_RUNS 8
#define MAX_SWEEPS 60
#define CONVERGED 1e-10

/* J^-1 of a 6x6 by Gauss-Jordan with partial pivoting; 0 if a pivot is exactly zero. */
static int invert6(const double *j, double *inv) {
    double a[6][12];
    for (int r = 0; r < 6; ++r) {
        for (int c = 0; c < 6; ++c) {
            a[r][c] = j[6 * r + c];
            a[r][6 + c] = (r == c) ? 1.0 : 0.0;
        }
    }
    for (int c = 0; c < 6; ++c) {
        int p = c;
        double best = fabs(a[c][c]);
        for (int r = c + 1; r < 6; ++r) {
            if (fabs(a[r][c]) > best) {
                best = fabs(a[r][c]);
                p = r;
            }
        }
        if (best == 0.0) return 0;
        if (p != c) {
            for (int k = 0; k < 12; ++k) {
                double t = a[c][k];
                a[c][k] = a[p][k];
                a[p][k] = t;
            }
        }
        double piv = 1.0 / a[c][c];
        for (int k = 0; k < 12; ++k) a[c][k] *= piv;
        for (int r = 0; r < 6; ++r) {
            if (r == c) continue;
            double f = a[r][c];
            if (f == 0.0) continue;
            for (int k = 0; k < 12; ++k) a[r][k] -= f * a[c][k];
        }
    }
    for (int r = 0; r < 6; ++r)
        for (int c = 0; c < 6; ++c) inv[6 * r + c] = a[r][6 + c];
    return 1;
}

/* out = D(J) a by the one-sided Jacobi SVD (see the module notes). */
static double damped_svd_solve(const double *j, const double *a, double *out, double sigma,
                               double damping, double *v0) {
    double b[6][6], v[6][6];   /* b[k][c]: column c of B = J V, row k; v[k][c] likewise */
    if (v0 != NULL) {          /* warm start: V of the run's last SVD, re-orthonormalised */
        for (int r = 0; r < 6; ++r)
            for (int c = 0; c < 6; ++c) v[r][c] = v0[6 * r + c];
        for (int c = 0; c < 6; ++c) {          /* modified Gram-Schmidt on the columns */
            for (int p = 0; p < c; ++p) {
                double d = 0.0;
                for (int k = 0; k < 6; ++k) d += v[k][p] * v[k][c];
                for (int k = 0; k < 6; ++k) v[k][c] -= d * v[k][p];
            }
            double nn = 0.0;
            for (int k = 0; k < 6; ++k) nn += v[k][c] * v[k][c];
            if (!(nn > 0.25) || !isfinite(nn)) goto cold;   /* not a rotation: start anew */
            nn = 1.0 / sqrt(nn);
            for (int k = 0; k < 6; ++k) v[k][c] *= nn;
        }
        for (int r = 0; r < 6; ++r)
            for (int c = 0; c < 6; ++c) {
                double acc = 0.0;
                for (int k = 0; k < 6; ++k) acc += j[6 * r + k] * v[k][c];
                b[r][c] = acc;
            }
    } else {
    cold:
        for (int r = 0; r < 6; ++r)
            for (int c = 0; c < 6; ++c) {
                b[r][c] = j[6 * r + c];
                v[r][c] = (r == c) ? 1.0 : 0.0;
            }
    }
    const double eps = 1e-15;
    double nrm[6];             /* |B_c|^2, recomputed each sweep, updated by each rotation */
    for (int sweep = 0; sweep < MAX_SWEEPS; ++sweep) {
        int rotated = 0;
        double worst = 0.0;    /* the sweep's largest |cos| between two columns rotated */
        for (int c = 0; c < 6; ++c) {
            double s2 = 0.0;
            for (int k = 0; k < 6; ++k) s2 += b[k][c] * b[k][c];
            nrm[c] = s2;
        }
        for (int p = 0; p < 5; ++p) {
            for (int q = p + 1; q < 6; ++q) {
                double alpha = nrm[p], beta = nrm[q], gamma = 0.0;
                for (int k = 0; k < 6; ++k) gamma += b[k][p] * b[k][q];
                double ab = sqrt(alpha * beta);
                if (gamma == 0.0 || fabs(gamma) <= eps * ab) continue;
                rotated = 1;
                if (fabs(gamma) > worst * ab) worst = fabs(gamma) / ab;
                double zeta = (beta - alpha) / (2.0 * gamma);
                double t = (zeta >= 0.0 ? 1.0 : -1.0) / (fabs(zeta) + sqrt(1.0 + zeta * zeta));
                double cs = 1.0 / sqrt(1.0 + t * t), sn = cs * t;
                nrm[p] = alpha - t * gamma;
                nrm[q] = beta + t * gamma;
                for (int k = 0; k < 6; ++k) {
                    double bp = b[k][p], bq = b[k][q];
                    b[k][p] = cs * bp - sn * bq;
                    b[k][q] = sn * bp + cs * bq;
                    double vp = v[k][p], vq = v[k][q];
                    v[k][p] = cs * vp - sn * vq;
                    v[k][q] = sn * vp + cs * vq;
                }
            }
        }
        /* Jacobi converges quadratically: after a sweep whose columns were all within
         * CONVERGED of orthogonal, the next one's would be within ~CONVERGED^2 (1e-20,
         * under eps): its rotations would change B and V by round-off only, so it is not
         * run (the last of the ~3 sweeps a warm start takes). */
        if (!rotated || worst < CONVERGED) break;
    }
    double w[6];               /* w_c = (B_c . a) / (s_c^2 + lam_c^2) */
    double smin2 = INFINITY;
    for (int c = 0; c < 6; ++c) {
        double s2 = 0.0, ba = 0.0;
        for (int k = 0; k < 6; ++k) {
            s2 += b[k][c] * b[k][c];
            ba += b[k][c] * a[k];
        }
        if (s2 < smin2) smin2 = s2;
        double lam2 = (s2 < sigma * sigma) ? damping * damping * (1.0 - s2 / (sigma * sigma))
                                           : 0.0;
        double den = s2 + lam2;
        w[c] = (den > 0.0) ? ba / den : 0.0;
    }
    for (int r = 0; r < 6; ++r) {
        double acc = 0.0;
        for (int c = 0; c < 6; ++c) acc += v[r][c] * w[c];
        out[r] = acc;
    }
    if (v0 != NULL)
        for (int r = 0; r < 6; ++r)
            for (int c = 0; c < 6; ++c) v0[6 * r + c] = v[r][c];
    return smin2;
}

/* hint (may be NULL), per run, read and written: 1 where the run's last SVD had a singular
 * value under sigma/2, so that its J is likely still damped: the Gauss-Jordan try is
 * skipped and the SVD runs at once (it gives D for any J, J^-1 where no singular value is
 * under sigma: the same result up to round-off either way), else 0. */
static void damped_solve_one(const double *j, const double *a, double *out, double sigma,
                             double damping, double *v0, double *hint) {
    for (int k = 0; k < 36; ++k) {
        if (!isfinite(j[k])) goto nan;
    }
    for (int k = 0; k < 6; ++k) {
        if (!isfinite(a[k])) goto nan;
    }
    double inv[36];
    if (hint != NULL && *hint != 0.0) goto svd;
    if (invert6(j, inv)) {
        double norm2 = 0.0;
        for (int k = 0; k < 36; ++k) norm2 += inv[k] * inv[k];
        if (isfinite(norm2) && sqrt(norm2) * sigma < 1.0 - 1e-9) {
            for (int r = 0; r < 6; ++r) {
                double acc = 0.0;
                for (int c = 0; c < 6; ++c) acc += inv[6 * r + c] * a[c];
                out[r] = acc;
            }
            if (hint != NULL) *hint = 0.0;
            return;
        }
    }
svd:;
    double smin2 = damped_svd_solve(j, a, out, sigma, damping, v0);
    if (hint != NULL) *hint = (smin2 < 0.25 * sigma * sigma) ? 1.0 : 0.0;
    return;
nan:
    for (int k = 0; k < 6; ++k) out[k] = NAN;
}

static void rotvec_one(const double *r, double *out, double *wide) {
    double v0 = r[7] - r[5], v1 = r[2] - r[6], v2 = r[3] - r[1];
    double sn = 0.5 * sqrt(v0 * v0 + v1 * v1 + v2 * v2);
    double cs = 0.5 * ((r[0] + r[4] + r[8]) - 1.0);
    double theta = atan2(sn, cs);
    double factor = (sn < 1e-8) ? 1.0 + theta * theta / 6.0 : theta / sn;
    double h = 0.5 * factor;
    out[0] = v0 * h;
    out[1] = v1 * h;
    out[2] = v2 * h;
    *wide = (cs < 0.0) ? 1.0 : 0.0;
}


static inline void cross3(const double *a, const double *b, double *out) {
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

static void task_terms_one(const double *axis, const double *anchor, const double *ps,
                           const double *rm, const double *qd, const double *pd,
                           const double *rd, const double *xdd, const double *upto,
                           double *j, double *e, double *de, double *wide) {
    for (int k = 0; k < 6; ++k) {
        double d[3] = {ps[0] - anchor[3 * k], ps[1] - anchor[3 * k + 1],
                       ps[2] - anchor[3 * k + 2]};
        double lin[3];
        cross3(axis + 3 * k, d, lin);
        for (int r = 0; r < 3; ++r) {
            j[6 * r + k] = lin[r] * upto[k];
            j[6 * (r + 3) + k] = axis[3 * k + r] * upto[k];
        }
    }
    for (int r = 0; r < 3; ++r) e[r] = pd[r] - ps[r];
    double m[9];               /* R_d R^T */
    for (int a = 0; a < 3; ++a)
        for (int b = 0; b < 3; ++b)
            m[3 * a + b] = rd[3 * a] * rm[3 * b] + rd[3 * a + 1] * rm[3 * b + 1]
                           + rd[3 * a + 2] * rm[3 * b + 2];
    rotvec_one(m, e + 3, wide);
    for (int r = 0; r < 6; ++r) {
        double acc = 0.0;
        for (int c = 0; c < 6; ++c) acc += j[6 * r + c] * qd[c];
        de[r] = xdd[r] - acc;
    }
}

static void jdot_qd_one(const double *ps, const double *qd, const double *cvel,
                        const double *cdd, const double *origin, const double *upto,
                        double *out) {
    double acc[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
    for (int k = 0; k < 6; ++k) {
        double w = qd[k] * upto[k];
        for (int c = 0; c < 6; ++c) acc[c] += cdd[6 * k + c] * w;
    }
    double r[3] = {ps[0] - origin[0], ps[1] - origin[1], ps[2] - origin[2]};
    double wr[3], vs[3], awr[3], wvs[3];
    cross3(cvel, r, wr);
    for (int c = 0; c < 3; ++c) vs[c] = cvel[3 + c] + wr[c];
    cross3(acc, r, awr);
    cross3(cvel, vs, wvs);
    for (int c = 0; c < 3; ++c) {
        out[3 + c] = acc[c];
        out[c] = (acc[3 + c] + awr[c]) + wvs[c];
    }
}

/* ---------------------------------------------------------------- the Slotine-Li regressor */

/* Phi (6 x 10, rows [F; n], Pinocchio's parameter order m, mc_x, mc_y, mc_z, I_xx, I_xy,
 * I_yy, I_xz, I_yz, I_zz about the body origin) of f = I A + V x* I V in body coordinates
 * (Pinocchio's bodyRegressor): w, v the angular and linear velocity, al, a the angular and
 * linear spatial acceleration.  F = m b + al x mc + w x (w x mc), n = mc x b + I al +
 * w x (I w), b = a + w x v; written out per column (w x (w x e) = w (w.e) - e |w|^2). */
static void body_regressor(const double *w, const double *v, const double *al,
                           const double *a, double phi[6][10]) {
    double b[3], wv[3];
    cross3(w, v, wv);
    for (int k = 0; k < 3; ++k) b[k] = a[k] + wv[k];
    double ww = w[0] * w[0] + w[1] * w[1] + w[2] * w[2];
    double w00 = w[0] * w[0], w11 = w[1] * w[1], w22 = w[2] * w[2];
    double w01 = w[0] * w[1], w02 = w[0] * w[2], w12 = w[1] * w[2];
    /* m */
    phi[0][0] = b[0]; phi[1][0] = b[1]; phi[2][0] = b[2];
    phi[3][0] = 0.0; phi[4][0] = 0.0; phi[5][0] = 0.0;
    /* mc: F = ([al]x + w w^T - |w|^2 1) mc, n = -[b]x mc */
    phi[0][1] = w00 - ww;     phi[0][2] = -al[2] + w01; phi[0][3] = al[1] + w02;
    phi[1][1] = al[2] + w01;  phi[1][2] = w11 - ww;     phi[1][3] = -al[0] + w12;
    phi[2][1] = -al[1] + w02; phi[2][2] = al[0] + w12;  phi[2][3] = w22 - ww;
    phi[3][1] = 0.0;   phi[3][2] = b[2];  phi[3][3] = -b[1];
    phi[4][1] = -b[2]; phi[4][2] = 0.0;   phi[4][3] = b[0];
    phi[5][1] = b[1];  phi[5][2] = -b[0]; phi[5][3] = 0.0;
    /* inertia: F = 0, n = E al + w x (E w) per entry */
    for (int c = 4; c < 10; ++c) phi[0][c] = phi[1][c] = phi[2][c] = 0.0;
    phi[3][4] = al[0];       phi[4][4] = w02;         phi[5][4] = -w01;        /* I_xx */
    phi[3][5] = al[1] - w02; phi[4][5] = al[0] + w12; phi[5][5] = w00 - w11;   /* I_xy */
    phi[3][6] = -w12;        phi[4][6] = al[1];       phi[5][6] = w01;         /* I_yy */
    phi[3][7] = al[2] + w01; phi[4][7] = w22 - w00;   phi[5][7] = al[0] - w12; /* I_xz */
    phi[3][8] = w11 - w22;   phi[4][8] = al[2] - w01; phi[5][8] = al[1] + w02; /* I_yz */
    phi[3][9] = w12;         phi[4][9] = -w02;        phi[5][9] = al[2];       /* I_zz */
}

/* Phi of every body j for velocity u, acceleration acc and gravity grav (world), on the
 * chain's world axes ax, anchors an, body origins o and rotations rot (row-major,
 * world-from-body): the recursive Newton-Euler's forward pass in world coordinates at the
 * world origin (S_j = (a_j, p_j x a_j), V_j = V_{j-1} + S_j u_j, A_j = A_{j-1} + S_j acc_j
 * + (V_{j-1} x_m S_j) u_j, A_base = (0, -g)), each body's V and A then in its own frame. */
static void rnea_phi(const double *ax, const double *an, const double *o, const double *rot,
                     const double *u, const double *acc, const double *grav,
                     double phi[6][6][10]) {
    double vw[3] = {0.0, 0.0, 0.0}, vl[3] = {0.0, 0.0, 0.0};
    double aw[3] = {0.0, 0.0, 0.0}, alin[3] = {-grav[0], -grav[1], -grav[2]};
    for (int j = 0; j < 6; ++j) {
        const double *a = ax + 3 * j, *p = an + 3 * j;
        double l[3], wa[3], wl[3], va[3];
        cross3(p, a, l);
        cross3(vw, a, wa);
        cross3(vw, l, wl);
        cross3(vl, a, va);
        for (int k = 0; k < 3; ++k) {
            aw[k] += a[k] * acc[j] + wa[k] * u[j];
            alin[k] += l[k] * acc[j] + (wl[k] + va[k]) * u[j];
            vw[k] += a[k] * u[j];
            vl[k] += l[k] * u[j];
        }
        const double *R = rot + 9 * j, *oj = o + 3 * j;
        double wo[3], ao[3], lv[3], la[3], wb[3], vb[3], alb[3], ab[3];
        cross3(vw, oj, wo);
        cross3(aw, oj, ao);
        for (int k = 0; k < 3; ++k) {
            lv[k] = vl[k] + wo[k];
            la[k] = alin[k] + ao[k];
        }
        for (int k = 0; k < 3; ++k) {
            wb[k] = R[k] * vw[0] + R[3 + k] * vw[1] + R[6 + k] * vw[2];
            vb[k] = R[k] * lv[0] + R[3 + k] * lv[1] + R[6 + k] * lv[2];
            alb[k] = R[k] * aw[0] + R[3 + k] * aw[1] + R[6 + k] * aw[2];
            ab[k] = R[k] * la[0] + R[3 + k] * la[1] + R[6 + k] * la[2];
        }
        body_regressor(wb, vb, alb, ab, phi[j]);
    }
}

/* Y (6 x 60) = 1/4 [Y^{2g}(q, qd + w, 2a) - Y^{-2g}(q, qd - w, -2a)] (regressor.py's
 * slotine_li_many): the two forward passes' Phi differenced, then projected once,
 * Y[i, 10 j + c] = S_i^T Phi_j[:, c] for i <= j with S_i in body j's frame:
 * (R^T (a_i x (o_j - p_i)); R^T a_i). */
static void slotine_li_one(const double *ax, const double *an, const double *o,
                           const double *rot, const double *qd, const double *w,
                           const double *a, const double *g, double *y) {
    double up[6], um[6], ap[6], am[6], gp[3], gm[3];
    double phi_p[6][6][10], phi_m[6][6][10];
    for (int k = 0; k < 6; ++k) {
        up[k] = qd[k] + w[k];
        um[k] = qd[k] - w[k];
        ap[k] = 2.0 * a[k];
        am[k] = -ap[k];
    }
    for (int k = 0; k < 3; ++k) {
        gp[k] = 2.0 * g[k];
        gm[k] = -gp[k];
    }
    rnea_phi(ax, an, o, rot, up, ap, gp, phi_p);
    rnea_phi(ax, an, o, rot, um, am, gm, phi_m);
    for (int j = 0; j < 6; ++j)
        for (int r = 0; r < 6; ++r)
            for (int c = 0; c < 10; ++c) phi_p[j][r][c] = 0.25 * (phi_p[j][r][c] - phi_m[j][r][c]);
    for (int k = 0; k < 360; ++k) y[k] = 0.0;
    for (int j = 0; j < 6; ++j) {
        const double *R = rot + 9 * j, *oj = o + 3 * j;
        for (int i = 0; i <= j; ++i) {
            const double *ai = ax + 3 * i, *p = an + 3 * i;
            double d[3] = {oj[0] - p[0], oj[1] - p[1], oj[2] - p[2]}, lw[3], sa[3], sl[3];
            cross3(ai, d, lw);
            for (int k = 0; k < 3; ++k) {
                sa[k] = R[k] * ai[0] + R[3 + k] * ai[1] + R[6 + k] * ai[2];
                sl[k] = R[k] * lw[0] + R[3 + k] * lw[1] + R[6 + k] * lw[2];
            }
            double *row = y + 60 * i + 10 * j;
            double (*f)[10] = phi_p[j];
            for (int c = 0; c < 10; ++c)
                row[c] = sl[0] * f[0][c] + sl[1] * f[1][c] + sl[2] * f[2][c]
                         + sa[0] * f[3][c] + sa[1] * f[4][c] + sa[2] * f[5][c];
        }
    }
}

static PyObject *damped_solve(PyObject *self, PyObject *args) {
    PyObject *jo, *ao, *oo, *vo = Py_None, *ho = Py_None;
    double sigma, damping;
    if (!PyArg_ParseTuple(args, "OOOdd|OO", &jo, &ao, &oo, &sigma, &damping, &vo, &ho))
        return NULL;
    Py_buffer jb, ab, ob, vb, hb;
    int have_v = 0, have_h = 0;
    if (get_buffer(jo, &jb, 0, -1, "j") < 0) return NULL;
    Py_ssize_t n = jb.len / (36 * 8);
    if (jb.len != n * 36 * 8) {
        PyErr_SetString(PyExc_ValueError, "j must hold n 6x6 matrices");
        PyBuffer_Release(&jb);
        return NULL;
    }
    if (get_buffer(ao, &ab, 0, 6 * n, "a") < 0) {
        PyBuffer_Release(&jb);
        return NULL;
    }
    if (get_buffer(oo, &ob, 1, 6 * n, "out") < 0) {
        PyBuffer_Release(&jb);
        PyBuffer_Release(&ab);
        return NULL;
    }
    if (vo != Py_None) {
        if (get_buffer(vo, &vb, 1, 36 * n, "v") < 0) {
            PyBuffer_Release(&jb);
            PyBuffer_Release(&ab);
            PyBuffer_Release(&ob);
            return NULL;
        }
        have_v = 1;
    }
    if (ho != Py_None) {
        if (get_buffer(ho, &hb, 1, n, "hint") < 0) {
            PyBuffer_Release(&jb);
            PyBuffer_Release(&ab);
            PyBuffer_Release(&ob);
            if (have_v) PyBuffer_Release(&vb);
            return NULL;
        }
        have_h = 1;
    }
    const double *j = (const double *)jb.buf, *a = (const double *)ab.buf;
    double *out = (double *)ob.buf, *v = have_v ? (double *)vb.buf : NULL;
    double *h = have_h ? (double *)hb.buf : NULL;
    if (n >= GIL_FREE_RUNS) {
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t i = 0; i < n; ++i)
            damped_solve_one(j + 36 * i, a + 6 * i, out + 6 * i, sigma, damping,
                             v ? v + 36 * i : NULL, h ? h + i : NULL);
        Py_END_ALLOW_THREADS
    } else {
        for (Py_ssize_t i = 0; i < n; ++i)
            damped_solve_one(j + 36 * i, a + 6 * i, out + 6 * i, sigma, damping,
                             v ? v + 36 * i : NULL, h ? h + i : NULL);
    }
    PyBuffer_Release(&jb);
    PyBuffer_Release(&ab);
    PyBuffer_Release(&ob);
    if (have_v) PyBuffer_Release(&vb);
    if (have_h) PyBuffer_Release(&hb);
    Py_RETURN_NONE;
}

static PyObject *rotvec(PyObject *self, PyObject *args) {
    PyObject *ro, *oo, *wo;
    if (!PyArg_ParseTuple(args, "OOO", &ro, &oo, &wo)) return NULL;
    Py_buffer rb, ob, wb;
    if (get_buffer(ro, &rb, 0, -1, "r") < 0) return NULL;
    Py_ssize_t n = rb.len / (9 * 8);
    if (rb.len != n * 9 * 8) {
        PyErr_SetString(PyExc_ValueError, "r must hold n 3x3 matrices");
        PyBuffer_Release(&rb);
        return NULL;
    }
    if (get_buffer(oo, &ob, 1, 3 * n, "out") < 0) {
        PyBuffer_Release(&rb);
        return NULL;
    }
    if (get_buffer(wo, &wb, 1, n, "wide") < 0) {
        PyBuffer_Release(&rb);
        PyBuffer_Release(&ob);
        return NULL;
    }
    const double *r = (const double *)rb.buf;
    double *out = (double *)ob.buf, *wide = (double *)wb.buf;
    for (Py_ssize_t i = 0; i < n; ++i) rotvec_one(r + 9 * i, out + 3 * i, wide + i);
    PyBuffer_Release(&rb);
    PyBuffer_Release(&ob);
    PyBuffer_Release(&wb);
    Py_RETURN_NONE;
}


/* The buffers of one call: each either n*k elements (per run) or k (one for all). */
typedef struct {
    Py_buffer view;
    int have;
    Py_ssize_t step;   /* elements between runs: k, or 0 for one shared */
} Arg;

static int get_arg(PyObject *obj, Arg *arg, int writable, Py_ssize_t n, Py_ssize_t k,
                   int shared_ok, const char *name) {
    if (get_buffer(obj, &arg->view, writable, -1, name) < 0) return -1;
    arg->have = 1;
    Py_ssize_t items = arg->view.len / 8;
    if (items == n * k) {
        arg->step = k;
    } else if (shared_ok && items == k) {
        arg->step = 0;
    } else {
        PyErr_Format(PyExc_ValueError, "%s must have %zd%s elements, got %zd", name, n * k,
                     shared_ok ? " (or one run's)" : "", items);
        return -1;
    }
    return 0;
}

static void release_args(Arg *args, int count) {
    for (int i = 0; i < count; ++i)
        if (args[i].have) PyBuffer_Release(&args[i].view);
}

static PyObject *task_terms(PyObject *self, PyObject *args) {
    PyObject *o[13];
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOOOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5],
                          &o[6], &o[7], &o[8], &o[9], &o[10], &o[11], &o[12]))
        return NULL;
    static const char *names[13] = {"axis", "anchor", "site_pos", "site_mat", "qd", "p_d",
                                    "r_d", "xd_d", "upto", "j", "e", "de", "wide"};
    static const Py_ssize_t ks[13] = {18, 18, 3, 9, 6, 3, 9, 6, 6, 36, 6, 6, 1};
    Arg a[13];
    memset(a, 0, sizeof(a));
    Py_buffer probe;
    if (get_buffer(o[4], &probe, 0, -1, "qd") < 0) return NULL;
    Py_ssize_t n = probe.len / (6 * 8);
    PyBuffer_Release(&probe);
    for (int i = 0; i < 13; ++i) {
        int shared = (i >= 5 && i <= 8);
        if (get_arg(o[i], &a[i], i >= 9, i == 8 ? 1 : n, ks[i], shared, names[i]) < 0) {
            release_args(a, 13);
            return NULL;
        }
    }
    const double *in[9];
    double *out[4];
    for (int i = 0; i < 9; ++i) in[i] = (const double *)a[i].view.buf;
    for (int i = 0; i < 4; ++i) out[i] = (double *)a[9 + i].view.buf;
    Py_ssize_t st5 = a[5].step, st6 = a[6].step, st7 = a[7].step;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t r = 0; r < n; ++r)
        task_terms_one(in[0] + 18 * r, in[1] + 18 * r, in[2] + 3 * r, in[3] + 9 * r,
                       in[4] + 6 * r, in[5] + st5 * r, in[6] + st6 * r, in[7] + st7 * r,
                       in[8], out[0] + 36 * r, out[1] + 6 * r, out[2] + 6 * r, out[3] + r);
    Py_END_ALLOW_THREADS
    release_args(a, 13);
    Py_RETURN_NONE;
}

static PyObject *jdot_qd(PyObject *self, PyObject *args) {
    PyObject *o[7];
    if (!PyArg_ParseTuple(args, "OOOOOOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6]))
        return NULL;
    static const char *names[7] = {"site_pos", "qd", "cvel", "cdof_dot", "origin", "upto",
                                   "out"};
    static const Py_ssize_t ks[7] = {3, 6, 6, 36, 3, 6, 6};
    Arg a[7];
    memset(a, 0, sizeof(a));
    Py_buffer probe;
    if (get_buffer(o[1], &probe, 0, -1, "qd") < 0) return NULL;
    Py_ssize_t n = probe.len / (6 * 8);
    PyBuffer_Release(&probe);
    for (int i = 0; i < 7; ++i) {
        if (get_arg(o[i], &a[i], i == 6, i == 5 ? 1 : n, ks[i], 0, names[i]) < 0) {
            release_args(a, 7);
            return NULL;
        }
    }
    const double *in[6];
    for (int i = 0; i < 6; ++i) in[i] = (const double *)a[i].view.buf;
    double *out = (double *)a[6].view.buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t r = 0; r < n; ++r)
        jdot_qd_one(in[0] + 3 * r, in[1] + 6 * r, in[2] + 6 * r, in[3] + 36 * r,
                    in[4] + 3 * r, in[5], out + 6 * r);
    Py_END_ALLOW_THREADS
    release_args(a, 7);
    Py_RETURN_NONE;
}

/* -------------------------------------------------------------- osc's step in one call */

static PyObject *osc_torque(PyObject *self, PyObject *args) {
    PyObject *o[19];
    double sigma, damping;
    PyObject *vo, *ho;
    int site, body, root;
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOOOOOOOOOOddOOiii", &o[0], &o[1], &o[2], &o[3],
                          &o[4], &o[5], &o[6], &o[7], &o[8], &o[9], &o[10], &o[11], &o[12],
                          &o[13], &o[14], &o[15], &o[16], &o[17], &o[18], &sigma, &damping,
                          &vo, &ho, &site, &body, &root))
        return NULL;
    static const char *names[21] = {"axis", "anchor", "site_xpos", "site_xmat", "qd", "cvel",
                                    "cdof_dot", "subtree_com", "p_d", "r_d", "xd_d", "xdd_d",
                                    "upto", "kp", "kv", "m", "bias", "out", "wide", "v",
                                    "hint"};
    Py_buffer probe;
    if (get_buffer(o[4], &probe, 0, -1, "qd") < 0) return NULL;
    Py_ssize_t n = probe.len / (6 * 8);
    PyBuffer_Release(&probe);
    if (n < 1) {
        PyErr_SetString(PyExc_ValueError, "qd must hold at least one run");
        return NULL;
    }
    Py_ssize_t per[3];         /* elements per run of site_xpos, cvel, subtree_com */
    const int probe_ix[3] = {2, 5, 7};
    for (int i = 0; i < 3; ++i) {
        if (get_buffer(o[probe_ix[i]], &probe, 0, -1, names[probe_ix[i]]) < 0) return NULL;
        per[i] = probe.len / 8 / n;
        PyBuffer_Release(&probe);
    }
    Py_ssize_t nsite = per[0] / 3, nb = per[1] / 6;
    if (site < 0 || site >= nsite || body < 0 || body >= nb || root < 0 || root >= nb) {
        PyErr_SetString(PyExc_ValueError, "site, body or root out of range");
        return NULL;
    }
    const Py_ssize_t ks[21] = {18, 18, 3 * nsite, 9 * nsite, 6, 6 * nb, 36, 3 * nb, 3, 9, 6,
                               6, 6, 6, 6, 36, 6, 6, 1, 36, 1};
    Arg a[21];
    memset(a, 0, sizeof(a));
    for (int i = 0; i < 21; ++i) {
        int shared = (i >= 8 && i <= 12);
        int writable = (i >= 17);
        PyObject *obj = (i == 19) ? vo : (i == 20) ? ho : o[i];
        if (get_arg(obj, &a[i], writable, i == 12 ? 1 : n, ks[i], shared, names[i]) < 0) {
            release_args(a, 21);
            return NULL;
        }
    }
    const double *in[17];
    for (int i = 0; i < 17; ++i) in[i] = (const double *)a[i].view.buf;
    double *out = (double *)a[17].view.buf, *wide = (double *)a[18].view.buf,
           *v = (double *)a[19].view.buf, *hint = (double *)a[20].view.buf;
    Py_ssize_t st8 = a[8].step, st9 = a[9].step, st10 = a[10].step, st11 = a[11].step;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t r = 0; r < n; ++r) {
        double j[36], e[6], de[6], jd[6], acc[6], x[6];
        const double *ps = in[2] + 3 * nsite * r + 3 * site;
        const double *qd = in[4] + 6 * r;
        task_terms_one(in[0] + 18 * r, in[1] + 18 * r, ps, in[3] + 9 * nsite * r + 9 * site,
                       qd, in[8] + st8 * r, in[9] + st9 * r, in[10] + st10 * r, in[12], j, e,
                       de, wide + r);
        jdot_qd_one(ps, qd, in[5] + 6 * nb * r + 6 * body, in[6] + 36 * r,
                    in[7] + 3 * nb * r + 3 * root, in[12], jd);
        const double *xdd = in[11] + st11 * r, *kp = in[13] + 6 * r, *kv = in[14] + 6 * r;
        for (int c = 0; c < 6; ++c) acc[c] = ((xdd[c] + kv[c] * de[c]) + kp[c] * e[c]) - jd[c];
        damped_solve_one(j, acc, x, sigma, damping, v + 36 * r, hint + r);
        const double *m = in[15] + 36 * r, *bias = in[16] + 6 * r;
        for (int row = 0; row < 6; ++row) {
            double t = 0.0;
            for (int c = 0; c < 6; ++c) t += m[6 * row + c] * x[c];
            out[6 * r + row] = t + bias[row];
        }
    }
    Py_END_ALLOW_THREADS
    release_args(a, 21);
    Py_RETURN_NONE;
}

/* ----------------------------------------------- C(q, qd) w by polarisation of the RNEA */

static void mul_inert(const double *i, const double *v, double *r) {   /* mju_mulInertVec */
    r[0] = i[0] * v[0] + i[3] * v[1] + i[4] * v[2] - i[8] * v[4] + i[7] * v[5];
    r[1] = i[3] * v[0] + i[1] * v[1] + i[5] * v[2] + i[8] * v[3] - i[6] * v[5];
    r[2] = i[4] * v[0] + i[5] * v[1] + i[2] * v[2] - i[7] * v[3] + i[6] * v[4];
    r[3] = i[8] * v[1] - i[7] * v[2] + i[9] * v[3];
    r[4] = i[6] * v[2] - i[8] * v[0] + i[9] * v[4];
    r[5] = i[7] * v[0] - i[6] * v[1] + i[9] * v[5];
}

static void cross_motion(const double *v, const double *m, double *r) {   /* mju_crossMotion */
    r[0] = -v[2] * m[1] + v[1] * m[2];
    r[1] = v[2] * m[0] - v[0] * m[2];
    r[2] = -v[1] * m[0] + v[0] * m[1];
    r[3] = -v[2] * m[4] + v[1] * m[5];
    r[4] = v[2] * m[3] - v[0] * m[5];
    r[5] = -v[1] * m[3] + v[0] * m[4];
    r[3] += -v[5] * m[1] + v[4] * m[2];
    r[4] += v[5] * m[0] - v[3] * m[2];
    r[5] += -v[4] * m[0] + v[3] * m[1];
}

static void cross_force(const double *v, const double *f, double *r) {   /* mju_crossForce */
    r[0] = -v[2] * f[1] + v[1] * f[2];
    r[1] = v[2] * f[0] - v[0] * f[2];
    r[2] = -v[1] * f[0] + v[0] * f[1];
    r[0] += -v[5] * f[4] + v[4] * f[5];
    r[1] += v[5] * f[3] - v[3] * f[5];
    r[2] += -v[4] * f[3] + v[3] * f[4];
    r[3] = -v[2] * f[4] + v[1] * f[5];
    r[4] = v[2] * f[3] - v[0] * f[5];
    r[5] = -v[1] * f[3] + v[0] * f[4];
}

/* Q(u) = C(q, u) u of a chain of 6 joints (motion axes cdof, link inertias in) */
static void rne_velocity(const double in[6][10], const double *cdof, const double *u,
                         double *q) {
    double vel[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0}, acc[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
    double f[6][6];
    for (int j = 0; j < 6; ++j) {
        double cdd[6], iv[6], ia[6], vf[6];
        const double *s = cdof + 6 * j;
        cross_motion(vel, s, cdd);
        for (int c = 0; c < 6; ++c) {
            vel[c] += s[c] * u[j];
            acc[c] += cdd[c] * u[j];
        }
        mul_inert(in[j], vel, iv);
        mul_inert(in[j], acc, ia);
        cross_force(vel, iv, vf);
        for (int c = 0; c < 6; ++c) f[j][c] = ia[c] + vf[c];
    }
    double sum[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
    for (int i = 5; i >= 0; --i) {
        double d = 0.0;
        for (int c = 0; c < 6; ++c) {
            sum[c] += f[i][c];
            d += cdof[6 * i + c] * sum[c];
        }
        q[i] = d;
    }
}

static void coriolis_one(const double *ci, const double *cdof, const double *qd,
                         const double *w, const double *link, Py_ssize_t nb, double *out) {
    double in[6][10];
    memset(in, 0, sizeof(in));
    for (Py_ssize_t b = 0; b < nb; ++b) {
        int j = (int)link[b];
        if (j < 0 || j > 5) continue;
        for (int k = 0; k < 10; ++k) in[j][k] += ci[10 * b + k];
    }
    double up[6], um[6], qp[6], qm[6];
    for (int j = 0; j < 6; ++j) {
        up[j] = qd[j] + w[j];
        um[j] = qd[j] - w[j];
    }
    rne_velocity((const double(*)[10])in, cdof, up, qp);
    rne_velocity((const double(*)[10])in, cdof, um, qm);
    for (int j = 0; j < 6; ++j) out[j] = (qp[j] - qm[j]) * 0.25;
}

static PyObject *coriolis(PyObject *self, PyObject *args) {
    PyObject *o[6];
    if (!PyArg_ParseTuple(args, "OOOOOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5]))
        return NULL;
    Py_buffer pb;
    if (get_buffer(o[4], &pb, 0, -1, "link") < 0) return NULL;
    Py_ssize_t nb = pb.len / 8;
    PyBuffer_Release(&pb);
    if (get_buffer(o[2], &pb, 0, -1, "qd") < 0) return NULL;
    Py_ssize_t n = pb.len / (6 * 8);
    PyBuffer_Release(&pb);
    static const char *names[6] = {"cinert", "cdof", "qd", "w", "link", "out"};
    const Py_ssize_t ks[6] = {10 * nb, 36, 6, 6, nb, 6};
    Arg a[6];
    memset(a, 0, sizeof(a));
    for (int i = 0; i < 6; ++i) {
        if (get_arg(o[i], &a[i], i == 5, i == 4 ? 1 : n, ks[i], 0, names[i]) < 0) {
            release_args(a, 6);
            return NULL;
        }
    }
    const double *in[5];
    for (int i = 0; i < 5; ++i) in[i] = (const double *)a[i].view.buf;
    double *out = (double *)a[5].view.buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t r = 0; r < n; ++r)
        coriolis_one(in[0] + 10 * nb * r, in[1] + 36 * r, in[2] + 6 * r, in[3] + 6 * r, in[4],
                     nb, out + 6 * r);
    Py_END_ALLOW_THREADS
    release_args(a, 6);
    Py_RETURN_NONE;
}

/* ------------------------------------------------------------------ smc's step in one call */

static PyObject *smc_torque(PyObject *self, PyObject *args) {
    PyObject *o[12];
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5],
                          &o[6], &o[7], &o[8], &o[9], &o[10], &o[11]))
        return NULL;
    static const char *names[12] = {"q", "qd", "q_d", "qd_d", "qdd_d", "lam", "k", "phi", "m",
                                    "bias", "s", "out"};
    static const Py_ssize_t ks[12] = {6, 6, 6, 6, 6, 6, 6, 6, 36, 6, 6, 6};
    Py_buffer probe;
    if (get_buffer(o[0], &probe, 0, -1, "q") < 0) return NULL;
    Py_ssize_t n = probe.len / (6 * 8);
    PyBuffer_Release(&probe);
    Arg a[12];
    memset(a, 0, sizeof(a));
    for (int i = 0; i < 12; ++i) {
        if (get_arg(o[i], &a[i], i >= 10, n, ks[i], i >= 2 && i <= 4, names[i]) < 0) {
            release_args(a, 12);
            return NULL;
        }
    }
    const double *in[10];
    for (int i = 0; i < 10; ++i) in[i] = (const double *)a[i].view.buf;
    double *sv = (double *)a[10].view.buf, *out = (double *)a[11].view.buf;
    Py_ssize_t st2 = a[2].step, st3 = a[3].step, st4 = a[4].step;
    for (Py_ssize_t r = 0; r < n; ++r) {
        const double *q = in[0] + 6 * r, *qd = in[1] + 6 * r, *qr = in[2] + st2 * r,
                     *qdr = in[3] + st3 * r, *qddr = in[4] + st4 * r, *lam = in[5] + 6 * r,
                     *k = in[6] + 6 * r, *phi = in[7] + 6 * r, *m = in[8] + 36 * r,
                     *bias = in[9] + 6 * r;
        double *s = sv + 6 * r, acc[6];
        for (int c = 0; c < 6; ++c) {
            double e = qr[c] - q[c], de = qdr[c] - qd[c];
            s[c] = lam[c] * e + de;
            double x = s[c] / phi[c];
            x = (x < -1.0) ? -1.0 : x;          /* np.maximum(x, -1): NaN stays NaN */
            x = (x > 1.0) ? 1.0 : x;            /* np.minimum(x, 1) */
            acc[c] = (x * k[c] + lam[c] * de) + qddr[c];
        }
        for (int row = 0; row < 6; ++row) {
            double t = 0.0;
            for (int c = 0; c < 6; ++c) t += m[6 * row + c] * acc[c];
            out[6 * r + row] = t + bias[row];
        }
    }
    release_args(a, 12);
    Py_RETURN_NONE;
}

/* ------------------------------------------------------------------ dob's step in one call */

static PyObject *dob_torque(PyObject *self, PyObject *args) {
    PyObject *o[18];
    int first, use_applied;
    double dt;
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOOOOOOOOOiid", &o[0], &o[1], &o[2], &o[3], &o[4],
                          &o[5], &o[6], &o[7], &o[8], &o[9], &o[10], &o[11], &o[12], &o[13],
                          &o[14], &o[15], &o[16], &o[17], &first, &use_applied, &dt))
        return NULL;
    static const char *names[18] = {"q", "qd", "q_d", "qd_d", "qdd_d", "kp", "kv", "k_o", "m",
                                    "bias", "ctqd", "g", "applied", "p0", "integral", "d_hat",
                                    "beta", "out"};
    static const Py_ssize_t ks[18] = {6, 6, 6, 6, 6, 6, 6, 6, 36, 6, 6, 6, 6, 6, 6, 6, 6, 6};
    Py_buffer probe;
    if (get_buffer(o[0], &probe, 0, -1, "q") < 0) return NULL;
    Py_ssize_t n = probe.len / (6 * 8);
    PyBuffer_Release(&probe);
    Arg a[18];
    memset(a, 0, sizeof(a));
    for (int i = 0; i < 18; ++i) {
        if (get_arg(o[i], &a[i], i >= 13, n, ks[i], i >= 2 && i <= 4, names[i]) < 0) {
            release_args(a, 18);
            return NULL;
        }
    }
    const double *in[13];
    for (int i = 0; i < 13; ++i) in[i] = (const double *)a[i].view.buf;
    double *st[5];
    for (int i = 0; i < 5; ++i) st[i] = (double *)a[13 + i].view.buf;
    Py_ssize_t s2 = a[2].step, s3 = a[3].step, s4 = a[4].step;
    for (Py_ssize_t r = 0; r < n; ++r) {
        const double *q = in[0] + 6 * r, *qd = in[1] + 6 * r, *qr = in[2] + s2 * r,
                     *qdr = in[3] + s3 * r, *qddr = in[4] + s4 * r, *kp = in[5] + 6 * r,
                     *kv = in[6] + 6 * r, *ko = in[7] + 6 * r, *m = in[8] + 36 * r,
                     *bias = in[9] + 6 * r, *ctqd = in[10] + 6 * r, *g = in[11] + 6 * r,
                     *applied = in[12] + 6 * r;
        double *p0 = st[0] + 6 * r, *integral = st[1] + 6 * r, *d_hat = st[2] + 6 * r,
               *beta = st[3] + 6 * r, *out = st[4] + 6 * r;
        double p[6], bnow[6], acc[6];
        for (int row = 0; row < 6; ++row) {
            double t = 0.0;
            for (int c = 0; c < 6; ++c) t += m[6 * row + c] * qd[c];
            p[row] = t;
            bnow[row] = ctqd[row] - g[row];
        }
        if (first) {
            for (int c = 0; c < 6; ++c) p0[c] = p[c];
        } else if (use_applied) {
            for (int c = 0; c < 6; ++c) integral[c] += ((applied[c] + beta[c]) + d_hat[c]) * dt;
        }
        for (int c = 0; c < 6; ++c) {
            d_hat[c] = ko[c] * ((p[c] - p0[c]) - integral[c]);
            acc[c] = ((qr[c] - q[c]) * kp[c] + (qdr[c] - qd[c]) * kv[c]) + qddr[c];
        }
        for (int row = 0; row < 6; ++row) {
            double t = 0.0;
            for (int c = 0; c < 6; ++c) t += m[6 * row + c] * acc[c];
            out[row] = (t + bias[row]) - d_hat[row];
        }
        if (use_applied) {
            for (int c = 0; c < 6; ++c) beta[c] = bnow[c];
        } else {
            for (int c = 0; c < 6; ++c) integral[c] += ((out[c] + bnow[c]) + d_hat[c]) * dt;
        }
    }
    release_args(a, 18);
    Py_RETURN_NONE;
}

/* ------------------------------------------------------------ C^T qd of a serial chain */

static void coriolis_t_qd_one(const double *ci, const double *cv, const double *cdd,
                              const double *link, Py_ssize_t nb, double *out) {
    double h[6][6];            /* h[j]: the momentum of the bodies moving with joint j */
    memset(h, 0, sizeof(h));
    for (Py_ssize_t b = 0; b < nb; ++b) {
        int j = (int)link[b];
        if (j < 0 || j > 5) continue;
        const double *i = ci + 10 * b, *v = cv + 6 * b;
        double *r = h[j];      /* mju_mulInertVec(i, v), term for term */
        r[0] += i[0] * v[0] + i[3] * v[1] + i[4] * v[2] - i[8] * v[4] + i[7] * v[5];
        r[1] += i[3] * v[0] + i[1] * v[1] + i[5] * v[2] + i[8] * v[3] - i[6] * v[5];
        r[2] += i[4] * v[0] + i[5] * v[1] + i[2] * v[2] - i[7] * v[3] + i[6] * v[4];
        r[3] += i[8] * v[1] - i[7] * v[2] + i[9] * v[3];
        r[4] += i[6] * v[2] - i[8] * v[0] + i[9] * v[4];
        r[5] += i[7] * v[0] - i[6] * v[1] + i[9] * v[5];
    }
    double acc[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
    for (int j = 5; j >= 0; --j) {
        double d = 0.0;
        for (int c = 0; c < 6; ++c) {
            acc[c] += h[j][c];
            d += cdd[6 * j + c] * acc[c];
        }
        out[j] = d;
    }
}

static PyObject *coriolis_t_qd(PyObject *self, PyObject *args) {
    PyObject *o[5];
    if (!PyArg_ParseTuple(args, "OOOOO", &o[0], &o[1], &o[2], &o[3], &o[4])) return NULL;
    Py_buffer lb;
    if (get_buffer(o[3], &lb, 0, -1, "link") < 0) return NULL;
    Py_ssize_t nb = lb.len / 8;
    PyBuffer_Release(&lb);
    Py_buffer ob;
    if (get_buffer(o[4], &ob, 1, -1, "out") < 0) return NULL;
    Py_ssize_t n = ob.len / (6 * 8);
    PyBuffer_Release(&ob);
    static const char *names[5] = {"cinert", "cvel", "cdof_dot", "link", "out"};
    const Py_ssize_t ks[5] = {10 * nb, 6 * nb, 36, nb, 6};
    Arg a[5];
    memset(a, 0, sizeof(a));
    for (int i = 0; i < 5; ++i) {
        if (get_arg(o[i], &a[i], i == 4, i == 3 ? 1 : n, ks[i], 0, names[i]) < 0) {
            release_args(a, 5);
            return NULL;
        }
    }
    const double *ci = (const double *)a[0].view.buf, *cv = (const double *)a[1].view.buf,
                 *cdd = (const double *)a[2].view.buf, *link = (const double *)a[3].view.buf;
    double *out = (double *)a[4].view.buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t r = 0; r < n; ++r)
        coriolis_t_qd_one(ci + 10 * nb * r, cv + 6 * nb * r, cdd + 36 * r, link, nb,
                          out + 6 * r);
    Py_END_ALLOW_THREADS
    release_args(a, 5);
    Py_RETURN_NONE;
}

static PyObject *slotine_li(PyObject *self, PyObject *args) {
    PyObject *o[9];
    if (!PyArg_ParseTuple(args, "OOOOOOOOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6],
                          &o[7], &o[8]))
        return NULL;
    static const char *names[9] = {"axis", "anchor", "origin", "rot", "qd", "qr_d", "qr_dd",
                                   "gravity", "out"};
    static const Py_ssize_t ks[9] = {18, 18, 18, 54, 6, 6, 6, 3, 360};
    Arg a[9];
    memset(a, 0, sizeof(a));
    Py_buffer probe;
    if (get_buffer(o[4], &probe, 0, -1, "qd") < 0) return NULL;
    Py_ssize_t n = probe.len / (6 * 8);
    PyBuffer_Release(&probe);
    for (int i = 0; i < 9; ++i) {
        if (get_arg(o[i], &a[i], i == 8, i == 7 ? 1 : n, ks[i], 0, names[i]) < 0) {
            release_args(a, 9);
            return NULL;
        }
    }
    const double *in[8];
    for (int i = 0; i < 8; ++i) in[i] = (const double *)a[i].view.buf;
    double *out = (double *)a[8].view.buf;
    if (n >= GIL_FREE_RUNS) {
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t r = 0; r < n; ++r)
            slotine_li_one(in[0] + 18 * r, in[1] + 18 * r, in[2] + 18 * r, in[3] + 54 * r,
                           in[4] + 6 * r, in[5] + 6 * r, in[6] + 6 * r, in[7], out + 360 * r);
        Py_END_ALLOW_THREADS
    } else {
        for (Py_ssize_t r = 0; r < n; ++r)
            slotine_li_one(in[0] + 18 * r, in[1] + 18 * r, in[2] + 18 * r, in[3] + 54 * r,
                           in[4] + 6 * r, in[5] + 6 * r, in[6] + 6 * r, in[7], out + 360 * r);
    }
    release_args(a, 9);
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"damped_solve", damped_solve, METH_VARARGS,
     "damped_solve(j, a, out, sigma, damping): out_i = D(J_i) a_i (the damped inverse)."},
    {"rotvec", rotvec, METH_VARARGS,
     "rotvec(r, out, wide): rotation vectors of rotation matrices; wide marks cos < 0."},
    {"task_terms", task_terms, METH_VARARGS,
     "task_terms(axis, anchor, site_pos, site_mat, qd, p_d, r_d, xd_d, upto, j, e, de, "
     "wide): the flange Jacobian, pose and twist errors per run."},
    {"jdot_qd", jdot_qd, METH_VARARGS,
     "jdot_qd(site_pos, qd, cvel, cdof_dot, origin, upto, out): J-dot qd per run."},
    {"osc_torque", osc_torque, METH_VARARGS,
     "osc_torque(axis, anchor, site_xpos, site_xmat, qd, cvel, cdof_dot, subtree_com, p_d, "
     "r_d, xd_d, xdd_d, upto, kp, kv, m, bias, out, wide, sigma, damping, v, hint, site, "
     "body, root): osc's torque per run in one call."},
    {"coriolis", coriolis, METH_VARARGS,
     "coriolis(cinert, cdof, qd, w, link, out): C(q, qd) w per run (polarised RNEA)."},
    {"smc_torque", smc_torque, METH_VARARGS,
     "smc_torque(q, qd, q_d, qd_d, qdd_d, lam, k, phi, m, bias, s, out): smc's torque per "
     "run."},
    {"dob_torque", dob_torque, METH_VARARGS,
     "dob_torque(q, qd, q_d, qd_d, qdd_d, kp, kv, k_o, m, bias, ctqd, g, applied, p0, "
     "integral, d_hat, beta, out, first, use_applied, dt): dob's torque per run."},
    {"coriolis_t_qd", coriolis_t_qd, METH_VARARGS,
     "coriolis_t_qd(cinert, cvel, cdof_dot, link, out): C(q, qd)^T qd per run."},
    {"slotine_li", slotine_li, METH_VARARGS,
     "slotine_li(axis, anchor, origin, rot, qd, qr_d, qr_dd, gravity, out): the Slotine-Li "
     "regressor Y (n, 6, 60) of a serial chain of hinges."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_task_kernel",
    "The task-space laws' per-run 6x6 linear algebra in C (batched_laws.py).", -1, methods,
};

PyMODINIT_FUNC PyInit__task_kernel(void) { return PyModule_Create(&module); }
