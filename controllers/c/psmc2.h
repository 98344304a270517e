/*
 * psmc2.h -- C99 reference of Kikuuwe's PSMC2 family and of the admittance virtual object,
 * header-only, for n joints.
 *
 * The laws (the paper's numbering; corrected as in docs/errata.md):
 *   servo (36), one per joint, e = p_d - p:
 *     (36a) tau_f = M/T^2 (p_d(k) - 2 p_d(k-1) + p_d(k-2))
 *     (36b) sigma = e + H/T (e - e(k-1)) + J/T^2 (e - 2 e(k-1) + e(k-2))
 *     (36c) tau*  = tau_f + Cs sigma + C1 a(k-1) - C2 a(k-2) + C3 a(k-3)
 *     (36d) tau   = F sat(tau* / F)                      (|tau| <= F always)
 *     (36e) a(k)  = ((2B + KT) a(k-1) - B a(k-2) + T^2 (tau - tau_f)) / (B + KT + LT^2)
 *     with Cs, C1, C2, C3 of (31)-(34). PSMC2+AFF as set; PSMC2: M = 0; PSMC+AFF: J = 0;
 *     PSMC: M = J = 0. SPID(+AFF), the saturated PID (7) without anti-windup:
 *     I(k) = I(k-1) + T e, tau = F sat((M/T^2 nabla^2 p_d + B/T nabla e + K e + L I)/F).
 *   admittance (6)/(40), backward Euler of m p_d'' = -b p_d' - f + f_d:
 *     (40a) v_d(k) = (m v_d(k-1) - T (f - f_d)) / (m + bT)   (m/(m+bT) and T/(m+bT) precomputed)
 *     (40b) p_d(k) = p_d(k-1) + T v_d(k)
 *     and the optional limits on its own state: v_d clipped to [-v_max, v_max] before (40b);
 *     at p_d >= upper: p_d = upper, v_d = min(v_d, 0); at p_d <= lower: p_d = lower,
 *     v_d = max(v_d, 0) (an inelastic end stop). +-INFINITY means no limit.
 *
 * Same results as the Python controllers (controllers/psmc2.py, spid.py, admittance.py,
 * retune.py) to the last bit on one machine: every expression below is evaluated in the
 * Python's (numpy's) order, left to right, one rounding per operation. Compile it WITHOUT
 * floating-point contraction (gcc/clang: -ffp-contract=off; never -ffast-math): a fused
 * multiply-add rounds once where numpy rounds twice, and over a long saturated run those
 * last-bit differences are what would separate the C from the Python.
 *
 * Bumpless retune (retune = PSMC2_RETUNE_BUMPLESS; controllers/retune.py): at the first step
 * after psmc2_set_gains, tau*_old(k) is computed with the old coefficients, the target is
 * tau*_old (or F_old sat(tau*_old / F_old) on a joint whose F grew), and the proxy history
 * a(k-1..k-3) (SPID: I(k-1)) is shifted by one constant so that the new coefficients give
 * tau* = target. On a joint with L = 0 nothing is shifted (the paper's jump).
 *
 * REAL-TIME CONTRACT
 *   - No allocation, no mutable globals (psmc2_field_name's read-only table aside), no I/O,
 *     no locks; libm use: fabs only (finite checks are comparisons). The caller owns all storage: a psmc2_servo with an array of n
 *     psmc2_joint, a psmc2_admittance with an array of n psmc2_vo_joint.
 *   - From the control thread: psmc2_step, psmc2_adm_step (O(n), no loop but over joints,
 *     constant time per joint), and psmc2_set_gains / psmc2_adm_set_params (O(n), a few
 *     divisions per joint; they validate first and change nothing when they refuse).
 *   - psmc2_init / psmc2_adm_init and psmc2_reset / psmc2_adm_reset may be called from any
 *     thread while the control thread is not stepping the same object (no internal locking:
 *     one object, one thread at a time).
 *   - Deterministic: no state outside the structs, no uninitialised reads (init writes
 *     every field), the same inputs give the same outputs bit for bit.
 *   - Bad input: a non-finite p_d or p on a joint gives tau = 0 on that joint, leaves its
 *     state as it was (the sample is skipped for that joint) and sets PSMC2_NONFINITE in
 *     the returned status; a result that would not be finite (an overflow) does the same
 *     with PSMC2_OVERFLOW. The admittance holds p_d on a joint whose f or f_d is not finite.
 *     So NaN never enters the state. (A joint skipped at the first step after a bumpless
 *     retune keeps its history unshifted.) Gains are refused by psmc2_check (returns the
 *     field).
 */
#ifndef PSMC2_H
#define PSMC2_H

#include <math.h>
#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

/* ---- types ------------------------------------------------------------------------------ */

/* The six servos of Sec. V-A. */
enum psmc2_variant {
    PSMC2_PSMC2_AFF = 0, /* (36), M and J as set */
    PSMC2_PSMC2 = 1,     /* (36), M = 0          */
    PSMC2_PSMC_AFF = 2,  /* (36), J = 0          */
    PSMC2_PSMC = 3,      /* (36), M = J = 0      */
    PSMC2_SPID_AFF = 4,  /* (7) clipped          */
    PSMC2_SPID = 5       /* (7) clipped, M = 0   */
};

enum psmc2_retune { PSMC2_RETUNE_PAPER = 0, PSMC2_RETUNE_BUMPLESS = 1 };

/* psmc2_check's results: 0 or the first field that fails. */
enum psmc2_field {
    PSMC2_OK = 0,
    PSMC2_BAD_K = 1, PSMC2_BAD_B, PSMC2_BAD_L, PSMC2_BAD_M, PSMC2_BAD_H, PSMC2_BAD_J,
    PSMC2_BAD_F,       /* F must be finite and > 0 */
    PSMC2_BAD_D,       /* K, B, L all zero: B + KT + LT^2 must be > 0 */
    PSMC2_BAD_DT,      /* T must be finite and > 0 */
    PSMC2_BAD_VARIANT, /* not one of enum psmc2_variant */
    PSMC2_BAD_RETUNE,  /* not one of enum psmc2_retune */
    PSMC2_BAD_N,       /* n = 0 or a NULL array */
    PSMC2_BAD_VO_M,    /* m must be finite and > 0 */
    PSMC2_BAD_VO_B,    /* b must be finite and >= 0 */
    PSMC2_BAD_VO_LIMITS /* NaN limit, lower > upper, or v_max <= 0 */
};

/* Status bits of psmc2_step / psmc2_adm_step. */
#define PSMC2_NONFINITE 1 /* an input was NaN or infinite on some joint: that joint skipped */
#define PSMC2_OVERFLOW 2  /* a result was not finite on some joint: that joint skipped */
#define PSMC2_SATURATED 4 /* |tau| = F on some joint (information, not an error) */

/* Gains of one joint, the units of controllers/gains.py (N, m, s; N m and rad for a joint). */
typedef struct {
    double K, B, L, M, H, J, F;
} psmc2_gains;

/* Coefficients of one joint (what the step reads). */
typedef struct {
    double Cs, C1, C2, C3, D, M_T2, H_T, J_T2, E1, B, T2, F, L; /* (36) */
    double B_T, K;                                               /* (7)  */
} psmc2_coef;

/* One joint's servo: coefficients, state, and the last outputs. */
typedef struct {
    psmc2_coef c, c_old;   /* c_old: the coefficients a pending bumpless retune matches */
    double a1, a2, a3;     /* proxy state a(k-1..k-3) of (36e); SPID: a1 is I(k-1) */
    double pd1, pd2, e1, e2;
    double tau, tau_star, sigma; /* of the last step (sigma: SPID reports e) */
} psmc2_joint;

typedef struct {
    int variant, retune, pending; /* pending: a bumpless retune waits for the next step */
    double dt;
    size_t n;
    psmc2_joint *j; /* n joints, owned by the caller */
} psmc2_servo;

/* Virtual-object parameters of one joint: m > 0, b >= 0, limits (+-INFINITY: none). */
typedef struct {
    double m, b, lower, upper, v_max;
} psmc2_vo_params;

typedef struct {
    double ca, cb, lower, upper, v_max; /* ca = m/(m+bT), cb = T/(m+bT) */
    double p_d, v_d;
} psmc2_vo_joint;

typedef struct {
    double dt;
    size_t n;
    psmc2_vo_joint *j; /* n joints, owned by the caller */
} psmc2_admittance;

/* ---- helpers -------------------------------------------------------------------------- */

static inline int psmc2_finite_(double x) { return x == x && fabs(x) <= 1.7976931348623157e308; }

static inline double psmc2_clip_(double x, double lo, double hi)
{ /* numpy's minimum(maximum(x, lo), hi) for non-NaN x */
    double y = x < lo ? lo : x;
    return y > hi ? hi : y;
}

/* Name of a psmc2_field, for messages. */
static inline const char *psmc2_field_name(int field)
{
    static const char *const names[] = {"ok", "K", "B", "L", "M", "H", "J", "F", "K, B, L (D)",
                                        "dt", "variant", "retune", "n", "m", "b", "limits"};
    return (field >= 0 && field <= PSMC2_BAD_VO_LIMITS) ? names[field] : "?";
}

/* Check one joint's gains and the sample time: PSMC2_OK or the first bad field. Every gain
 * must be finite and >= 0, F > 0, and B + KT + LT^2 > 0 (the (36e) denominator). */
static inline int psmc2_check(const psmc2_gains *g, double dt)
{
    if (!psmc2_finite_(dt) || !(dt > 0.0)) return PSMC2_BAD_DT;
    if (!psmc2_finite_(g->K) || !(g->K >= 0.0)) return PSMC2_BAD_K;
    if (!psmc2_finite_(g->B) || !(g->B >= 0.0)) return PSMC2_BAD_B;
    if (!psmc2_finite_(g->L) || !(g->L >= 0.0)) return PSMC2_BAD_L;
    if (!psmc2_finite_(g->M) || !(g->M >= 0.0)) return PSMC2_BAD_M;
    if (!psmc2_finite_(g->H) || !(g->H >= 0.0)) return PSMC2_BAD_H;
    if (!psmc2_finite_(g->J) || !(g->J >= 0.0)) return PSMC2_BAD_J;
    if (!psmc2_finite_(g->F) || !(g->F > 0.0)) return PSMC2_BAD_F;
    if (!(g->B + g->K * dt + g->L * dt * dt > 0.0)) return PSMC2_BAD_D;
    return PSMC2_OK;
}

/* The coefficients of one joint, in controllers/psmc2.py's order of operations. */
static inline void psmc2_coefficients_(psmc2_coef *c, const psmc2_gains *g0, int variant,
                                       double T)
{
    double K = g0->K, B = g0->B, L = g0->L, H = g0->H;
    double M = (variant == PSMC2_PSMC2 || variant == PSMC2_PSMC || variant == PSMC2_SPID)
                   ? 0.0 : g0->M;
    double J = (variant == PSMC2_PSMC_AFF || variant == PSMC2_PSMC) ? 0.0 : g0->J;
    double D = B + K * T + L * T * T;
    double den = J + H * T + T * T;
    c->D = D;
    c->Cs = T * D / den;                                                          /* (31) */
    c->C1 = (K * H - B + L * T * (2 * H + T)) / den
            + J * (B + 2 * K * T + 3 * L * T * T) / (T * T * den);                  /* (32) */
    c->C2 = ((K + L * T) * H - B) / den
            + J * (2 * B + 3 * K * T + 3 * L * T * T) / (T * T * den);              /* (33) */
    c->C3 = J * D / (T * T * den);                                                /* (34) */
    c->M_T2 = M / (T * T);
    c->H_T = H / T;
    c->J_T2 = J / (T * T);
    c->E1 = 2.0 * B + K * T;
    c->B = B;
    c->T2 = T * T;
    c->F = g0->F;
    c->L = L;
    c->B_T = B / T;
    c->K = K;
}

static inline int psmc2_is_spid_(int variant)
{
    return variant == PSMC2_SPID_AFF || variant == PSMC2_SPID;
}

/* ---- servo ---------------------------------------------------------------------------- */

/* Validate every joint's gains (g: n entries); PSMC2_OK or the first bad field, and the
 * joint in *joint (may be NULL). */
static inline int psmc2_check_all(const psmc2_gains *g, size_t n, double dt, size_t *joint)
{
    size_t i;
    for (i = 0; i < n; ++i) {
        int bad = psmc2_check(&g[i], dt);
        if (bad != PSMC2_OK) {
            if (joint) *joint = i;
            return bad;
        }
    }
    return PSMC2_OK;
}

/* Set new gains (n entries) from the next step; on a refusal nothing changes. */
static inline int psmc2_set_gains(psmc2_servo *s, const psmc2_gains *g, size_t *joint)
{
    size_t i;
    int bad = psmc2_check_all(g, s->n, s->dt, joint);
    if (bad != PSMC2_OK) return bad;
    for (i = 0; i < s->n; ++i) {
        if (s->retune == PSMC2_RETUNE_BUMPLESS && !s->pending) s->j[i].c_old = s->j[i].c;
        psmc2_coefficients_(&s->j[i].c, &g[i], s->variant, s->dt);
    }
    if (s->retune == PSMC2_RETUNE_BUMPLESS) s->pending = 1;
    return PSMC2_OK;
}

/* Start at rest (docs/errata.md, (36)): past p_d equal p_d0, past errors p_d0 - p0, a = 0. */
static inline void psmc2_reset(psmc2_servo *s, const double *p_d0, const double *p0)
{
    size_t i;
    for (i = 0; i < s->n; ++i) {
        psmc2_joint *j = &s->j[i];
        double e0 = p_d0[i] - p0[i];
        j->a1 = j->a2 = j->a3 = 0.0;
        j->pd1 = j->pd2 = p_d0[i];
        j->e1 = j->e2 = e0;
        j->tau = j->tau_star = j->sigma = 0.0;
    }
    s->pending = 0;
}

/* Set up a servo on the caller's joints[n]; gains g[n]; starts at rest at 0 (psmc2_reset).
 * Returns PSMC2_OK or the bad field (joint in *joint); on a refusal *s is unusable. */
static inline int psmc2_init(psmc2_servo *s, psmc2_joint *joints, size_t n, int variant,
                             int retune, double dt, const psmc2_gains *g, size_t *joint)
{
    size_t i;
    int bad;
    s->variant = variant;
    s->retune = retune;
    s->pending = 0;
    s->dt = dt;
    s->n = 0;
    s->j = joints;
    if (joints == NULL || g == NULL || n == 0) return PSMC2_BAD_N;
    if (variant < PSMC2_PSMC2_AFF || variant > PSMC2_SPID) return PSMC2_BAD_VARIANT;
    if (retune != PSMC2_RETUNE_PAPER && retune != PSMC2_RETUNE_BUMPLESS) return PSMC2_BAD_RETUNE;
    bad = psmc2_check_all(g, n, dt, joint);
    if (bad != PSMC2_OK) return bad;
    s->n = n;
    for (i = 0; i < n; ++i) {
        psmc2_coefficients_(&joints[i].c, &g[i], variant, dt);
        joints[i].c_old = joints[i].c;
        joints[i].a1 = joints[i].a2 = joints[i].a3 = 0.0;
        joints[i].pd1 = joints[i].pd2 = joints[i].e1 = joints[i].e2 = 0.0;
        joints[i].tau = joints[i].tau_star = joints[i].sigma = 0.0;
    }
    return PSMC2_OK;
}

/* (36a)-(36c) with coefficients c on joint j's state (the Python's order). */
static inline double psmc2_tau_star_(const psmc2_coef *c, const psmc2_joint *j, double p_d,
                                     double e)
{
    double tau_f = c->M_T2 * (p_d - 2.0 * j->pd1 + j->pd2);
    double sigma = e + c->H_T * (e - j->e1) + c->J_T2 * (e - 2.0 * j->e1 + j->e2);
    return tau_f + c->Cs * sigma + c->C1 * j->a1 - c->C2 * j->a2 + c->C3 * j->a3;
}

/* (7)'s tau* with coefficients c and integral I(k-1) = i_prev (spid.py's order). */
static inline double psmc2_spid_tau_star_(const psmc2_coef *c, const psmc2_joint *j,
                                          double p_d, double e, double dt, double i_prev)
{
    double integral = i_prev + dt * e;
    return c->M_T2 * (p_d - 2.0 * j->pd1 + j->pd2) + c->B_T * (e - j->e1) + c->K * e
           + c->L * integral;
}

/* Bumpless retune's target (controllers/retune.py, step 2). */
static inline double psmc2_retune_target_(double tau_star_old, double F_old, double F_new)
{
    return F_new > F_old ? psmc2_clip_(tau_star_old, -F_old, F_old) : tau_star_old;
}

/* Bumpless retune's shift (step 3): 0 where L = 0, the slope is not > 0 or it overflows. */
static inline double psmc2_retune_shift_(double goal, double tau_star_new, double per_unit,
                                         double L)
{
    double delta;
    if (!(L > 0.0 && per_unit > 0.0)) return 0.0;
    delta = (goal - tau_star_new) / per_unit;
    return psmc2_finite_(delta) ? delta : 0.0;
}

/* One sample for every joint: tau[i] from p_d[i], p[i]. Returns status bits (0: all well). */
static inline int psmc2_step(psmc2_servo *s, const double *p_d, const double *p, double *tau)
{
    size_t i;
    int status = 0, spid = psmc2_is_spid_(s->variant), bump = s->pending;
    double T = s->dt;
    s->pending = 0;
    for (i = 0; i < s->n; ++i) {
        psmc2_joint *j = &s->j[i];
        const psmc2_coef *c = &j->c;
        double e, out, ts, a1 = j->a1, a2 = j->a2, a3 = j->a3;
        if (!psmc2_finite_(p_d[i]) || !psmc2_finite_(p[i])) {
            tau[i] = 0.0;
            status |= PSMC2_NONFINITE;
            continue;
        }
        e = p_d[i] - p[i];
        if (spid) {
            double integral;
            if (bump) {
                double goal = psmc2_retune_target_(
                    psmc2_spid_tau_star_(&j->c_old, j, p_d[i], e, T, a1), j->c_old.F, c->F);
                a1 = a1 + psmc2_retune_shift_(goal, psmc2_spid_tau_star_(c, j, p_d[i], e, T, a1),
                                              c->L, c->L);
            }
            integral = a1 + T * e;
            ts = c->M_T2 * (p_d[i] - 2.0 * j->pd1 + j->pd2) + c->B_T * (e - j->e1) + c->K * e
                 + c->L * integral;
            out = psmc2_clip_(ts, -c->F, c->F);
            if (!psmc2_finite_(ts) || !psmc2_finite_(integral)) {
                tau[i] = 0.0;
                status |= PSMC2_OVERFLOW;
                continue;
            }
            j->a1 = integral;
            j->sigma = e;
        } else {
            double tau_f, sigma, a;
            if (bump) {
                double goal = psmc2_retune_target_(psmc2_tau_star_(&j->c_old, j, p_d[i], e),
                                                   j->c_old.F, c->F);
                double delta = psmc2_retune_shift_(goal, psmc2_tau_star_(c, j, p_d[i], e),
                                                   c->C1 - c->C2 + c->C3, c->L);
                a1 = a1 + delta;
                a2 = a2 + delta;
                a3 = a3 + delta;
            }
            tau_f = c->M_T2 * (p_d[i] - 2.0 * j->pd1 + j->pd2);                    /* (36a) */
            sigma = e + c->H_T * (e - j->e1) + c->J_T2 * (e - 2.0 * j->e1 + j->e2); /* (36b) */
            ts = tau_f + c->Cs * sigma + c->C1 * a1 - c->C2 * a2 + c->C3 * a3;      /* (36c) */
            out = psmc2_clip_(ts, -c->F, c->F);                                     /* (36d) */
            a = (c->E1 * a1 - c->B * a2 + c->T2 * (out - tau_f)) / c->D;            /* (36e) */
            if (!psmc2_finite_(ts) || !psmc2_finite_(a) || !psmc2_finite_(sigma)) {
                tau[i] = 0.0;
                status |= PSMC2_OVERFLOW;
                continue;
            }
            j->a3 = a2;
            j->a2 = a1;
            j->a1 = a;
            j->e2 = j->e1;
            j->sigma = sigma;
        }
        j->pd2 = j->pd1;
        j->pd1 = p_d[i];
        j->e1 = e;
        j->tau_star = ts;
        j->tau = out;
        tau[i] = out;
        if (out >= c->F || out <= -c->F) status |= PSMC2_SATURATED;
    }
    return status;
}

/* ---- admittance ----------------------------------------------------------------------- */

static inline int psmc2_adm_check(const psmc2_vo_params *v, double dt)
{
    if (!psmc2_finite_(dt) || !(dt > 0.0)) return PSMC2_BAD_DT;
    if (!psmc2_finite_(v->m) || !(v->m > 0.0)) return PSMC2_BAD_VO_M;
    if (!psmc2_finite_(v->b) || !(v->b >= 0.0)) return PSMC2_BAD_VO_B;
    if (v->lower != v->lower || v->upper != v->upper || !(v->lower <= v->upper)
        || !(v->v_max > 0.0))
        return PSMC2_BAD_VO_LIMITS;
    return PSMC2_OK;
}

/* New m, b and limits (n entries) from the next step; the state is kept. */
static inline int psmc2_adm_set_params(psmc2_admittance *a, const psmc2_vo_params *v,
                                       size_t *joint)
{
    size_t i;
    for (i = 0; i < a->n; ++i) {
        int bad = psmc2_adm_check(&v[i], a->dt);
        if (bad != PSMC2_OK) {
            if (joint) *joint = i;
            return bad;
        }
    }
    for (i = 0; i < a->n; ++i) {
        double den = v[i].m + v[i].b * a->dt;
        a->j[i].ca = v[i].m / den;
        a->j[i].cb = a->dt / den;
        a->j[i].lower = v[i].lower;
        a->j[i].upper = v[i].upper;
        a->j[i].v_max = v[i].v_max;
    }
    return PSMC2_OK;
}

/* Start at p_d0 with velocity 0. */
static inline void psmc2_adm_reset(psmc2_admittance *a, const double *p_d0)
{
    size_t i;
    for (i = 0; i < a->n; ++i) {
        a->j[i].p_d = p_d0[i];
        a->j[i].v_d = 0.0;
    }
}

static inline int psmc2_adm_init(psmc2_admittance *a, psmc2_vo_joint *joints, size_t n,
                                 double dt, const psmc2_vo_params *v, size_t *joint)
{
    size_t i;
    a->dt = dt;
    a->n = 0;
    a->j = joints;
    if (joints == NULL || v == NULL || n == 0) return PSMC2_BAD_N;
    if (!psmc2_finite_(dt) || !(dt > 0.0)) return PSMC2_BAD_DT;
    for (i = 0; i < n; ++i) {
        joints[i].ca = joints[i].cb = 0.0;
        joints[i].lower = joints[i].upper = joints[i].v_max = 0.0;
        joints[i].p_d = joints[i].v_d = 0.0;
    }
    a->n = n;
    {
        int bad = psmc2_adm_set_params(a, v, joint);
        if (bad != PSMC2_OK) a->n = 0;
        return bad;
    }
}

/* (40a)-(40b) and the limits: p_d[i] (out) from f[i], f_d[i]. Returns status bits. */
static inline int psmc2_adm_step(psmc2_admittance *a, const double *f, const double *f_d,
                                 double *p_d)
{
    size_t i;
    int status = 0;
    for (i = 0; i < a->n; ++i) {
        psmc2_vo_joint *j = &a->j[i];
        double v, p;
        if (!psmc2_finite_(f[i]) || !psmc2_finite_(f_d[i])) {
            p_d[i] = j->p_d;
            status |= PSMC2_NONFINITE;
            continue;
        }
        v = j->ca * j->v_d - j->cb * (f[i] - f_d[i]); /* (40a) */
        v = psmc2_clip_(v, -j->v_max, j->v_max);
        p = j->p_d + a->dt * v;                         /* (40b) */
        { /* controllers/admittance.py's numpy order: both tests on the unclipped p */
            int over = p >= j->upper, under = p <= j->lower;
            if (over) p = j->upper;
            else if (under) p = j->lower;
            if ((over && v > 0.0) || (under && v < 0.0)) v = 0.0;
        }
        if (!psmc2_finite_(p) || !psmc2_finite_(v)) {
            p_d[i] = j->p_d;
            status |= PSMC2_OVERFLOW;
            continue;
        }
        j->v_d = v;
        j->p_d = p;
        p_d[i] = p;
    }
    return status;
}

#ifdef __cplusplus
}
#endif

#endif /* PSMC2_H */
