#ifndef NC_BLOCK_PASS
/* The fixed-step closed-loop integrator of nestedctl, in C99 (see nestedctl/engine.py).
 *
 * Built at `pip install` as the extension nestedctl._engine and called through ctypes (which
 * releases the GIL during the call). A run is the interconnection of a plant block and a
 * controller block (nestedctl/blocks.py), integrated with classical RK4 at a fixed step h:
 *
 *     X' = M X + n r(t) + bu u - sum_s coef_s e_{row_s} F(X[vel_s], z_s)
 *
 * X holds the plant's states (2 for the rigid cart, 4 for the belt drive), in continuous mode
 * the controller's four slots (xa, x3, o1, o2), and a friction (LuGre bristle) state per site.
 * Continuous controller: M holds the controller and, without saturation, the plant input
 * (bu = 0); with saturation u = clip(urow X, +-u_max) enters through bu. Sampled controller
 * (ns = T / h steps a sample): M is the plant's alone and u is held between samples; at each
 * sample the measurements are taken (noise added, the position quantized, velocity ideal, a
 * backward difference or a filtered one), the discrete controller xc+ = A xc + B w,
 * u = C xc + D w (w = [r, y_m, v_m]) runs, u is saturated and DAC-quantized, and applied at
 * once or one sample later.
 *
 * The runs of a batch are integrated in lockstep blocks of NC_LANES runs (the innermost loops
 * run over the runs of a block, so that the compiler vectorizes across runs); the caller sorts
 * the runs into blocks with the same step count, layout, friction model and nonzero pattern of
 * M (engine.make_blocks). Each run's arithmetic is exactly the one of a run integrated alone:
 * the same operations in the same order, whatever block it is in and however the steps are
 * sliced into calls.
 *
 * Adding a friction model: give it a code in nestedctl/friction.py and a case in friction().
 */
#include <math.h>
#include <stddef.h>
#include <stdint.h>

#define NC_ABI 2
#define NC_LANES 16
#define NC_NARROW 4 /* the narrow blocks are run_block_4: change both together */
#define NX 10
#define NY 6
#define NC 4
#define N_CH 7
#define N_ACC 8
#define N_CARRY 11
#define N_PAR 10
#define N_LAYOUT 16
#define N_HW 8
#define C_SIN 0
#define C_COS 1
#define C_E 2
#define C_YR 3
#define C_UH 4  /* the input held now */
#define C_UN 5  /* the input computed at the last sample, applied at the next (one-sample delay) */
#define C_YMP 6 /* the measured position at the last sample */
#define C_VF 7  /* the filtered velocity */
#define C_W 8   /* the controller's input w = [r, y_m, v_m] at the last sample (3) */
#define CH_R 0
#define CH_Y 1
#define CH_YR 2
#define CH_U 3
#define CH_X3 4
#define CH_X3FB 5
#define CH_YM 6 /* the measured position (the last sample's, for a sampled controller) */
/* layout: integers every run of a block shares (engine.LAYOUT) */
#define LY_IY 0      /* the tracked output (the cart position) */
#define LY_SITES 1   /* friction sites, 1 or 2 */
#define LY_IV0 2     /* site 0: velocity, row, friction state */
#define LY_IR0 3
#define LY_IZ0 4
#define LY_IV1 5
#define LY_IR1 6
#define LY_IZ1 7
#define LY_NS 8      /* steps per sample of the controller, 0: continuous */
#define LY_NXC 9     /* states of the sampled controller */
#define LY_DELAY 10  /* 1: u applied one sample late */
#define LY_VEL 11    /* velocity measurement: 0 ideal, 1 backward difference, 2 filtered difference */
#define LY_SAT 12    /* continuous controller with a saturated input (u through bu) */
#define LY_REF 13    /* 0: sine (exact reference-model step phi), 1: r and yr from tables */
#define LY_MEVERY 14 /* the metrics are accumulated every this many steps (the sample instants of a discrete reference) */
#define LY_IMY 15    /* the measured position (sampled); the measured velocity is LY_IV0's plant velocity */
/* hw: per-run hardware figures (engine.HW) */
#define HW_UMAX 0
#define HW_DAC 1
#define HW_QPOS 2
#define HW_VFA 3   /* filter: vf <- a vf + (1 - a) d */
#define HW_NY 4    /* noise std on the position */
#define HW_NV 5    /* noise std on the velocity (ideal mode) */
#define HW_T 6     /* sample period */
#define HW_IMV 7   /* the measured velocity's index (as a double) */
#define STATUS_OK 0
#define STATUS_NONFINITE 1
#define STATUS_EXPLODED 2
#define EXPLODE_LIMIT 1e6
#define TANH_SATURATES 20.0
#define RESYNC 1024
#define BUMP_N 4096
#define CHECK_EVERY 16

/* friction codes and parameter layout: nestedctl/friction.py */
#define CODE_VISCOUS 0
#define CODE_STRIBECK 1
#define CODE_TABLE 2
#define CODE_LUGRE 3
#define P_SIGMA 0
#define P_FC 1
#define P_FS 2
#define P_VS 3
#define P_DELTA 4
#define P_VEPS 5
#define P_S0 6
#define P_S1 7
#define P_S2 8
#define P_SIGN 9

/* The batch: one structure of arrays, each indexed by run first (C order). Mirrored by
 * engine._CBatch; keep the two in the same order. */
typedef struct {
    int64_t n_runs;
    const double *M;         /* (B, NX, NX) */
    const double *nvec;      /* (B, NX) */
    const double *bu;        /* (B, NX) the held or saturated input's column */
    const double *urow;      /* (B, NX) continuous plant input u = urow . X */
    const double *x3row;     /* (B, NX) recorded x3 (continuous) */
    const double *fbrow;     /* (B, NX) recorded feedback (continuous) */
    const int64_t *layout;   /* (B, N_LAYOUT) */
    const double *coef;      /* (B, 2) friction-site coefficients */
    const double *hw;        /* (B, N_HW) */
    const double *cA;        /* (B, NC, NC) sampled controller */
    const double *cB;        /* (B, NC, 3) */
    const double *cC;        /* (B, 3, NC) outputs u, x3, x3fb */
    const double *cD;        /* (B, 3, 3) */
    const int64_t *fcode;    /* (B,) */
    const double *fpar;      /* (B, N_PAR) */
    const double *tv;        /* (B, tmax) table velocities */
    const double *tf;        /* (B, tmax) table forces */
    int64_t tmax;
    const int64_t *tn;       /* (B,) table lengths */
    const double *phi;       /* (B, NY, NY) exact reference-model step */
    const double *amp;       /* (B,) */
    const double *omega;     /* (B,) */
    const double *h;         /* (B,) */
    const int64_t *nsteps;   /* (B,) */
    const double *wprev;     /* (B,) start of the previous-period window (s) */
    const double *wlast;     /* (B,) start of the last-period window (s) */
    int64_t rec_every;
    int64_t n_rec;
    const double *bump;      /* (n_delta, 2, BUMP_N + 1) */
    const double *bump_meta; /* (n_delta, 2) */
    const int64_t *bump_idx; /* (B,) */
    const double *rtab;      /* (n_rt, rt_len): r at the start, middle and end of each step, 3 k + 0, 1, 2 (LY_REF 1) */
    const int64_t *rt_idx;   /* (B,) */
    int64_t rt_len;
    const double *yrtab;     /* (n_yt, yt_len): yr at the steps k h */
    const int64_t *yt_idx;   /* (B,) */
    int64_t yt_len;
    double *xs;              /* (B, NX) state, carried between calls */
    double *ys;              /* (B, NY) */
    double *carry;           /* (B, N_CARRY) */
    double *xcs;             /* (B, NC) sampled controller state */
    uint64_t *rng;           /* (B,) noise generator state */
    double *acc;             /* (B, N_ACC) */
    double *rec;             /* (B, N_CH, n_rec) */
    int64_t *status;         /* (B,) */
    int64_t *fail_step;      /* (B,) */
} nc_batch;

/* splitmix64: the noise stream of a run (seeded per run by the caller), and a standard normal
 * pair from it (Box-Muller) */
static inline uint64_t splitmix64(uint64_t *s)
{
    uint64_t z = (*s += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

static inline void normal_pair(uint64_t *s, double *a, double *b)
{
    double u1 = ((double)(splitmix64(s) >> 11) + 0.5) * 0x1.0p-53;
    double u2 = ((double)(splitmix64(s) >> 11) + 0.5) * 0x1.0p-53;
    double rad = sqrt(-2.0 * log(u1));
    double th = 6.283185307179586 * u2;
    *a = rad * cos(th);
    *b = rad * sin(th);
}

void nc_normals(uint64_t seed, int64_t n, double *out)
{
    uint64_t s = seed;
    for (int64_t i = 0; i + 1 < n; i += 2)
        normal_pair(&s, out + i, out + i + 1);
    if (n % 2) {
        double b;
        normal_pair(&s, out + n - 1, &b);
    }
}

int nc_abi(void) { return NC_ABI; }
int nc_lanes(void) { return NC_LANES; }

static inline double table_force(const double *tv, const double *tf, int64_t tn, double v)
{
    if (v <= tv[0])
        return tf[0] + (v - tv[0]) * (tf[1] - tf[0]) / (tv[1] - tv[0]);
    if (v >= tv[tn - 1])
        return tf[tn - 1] + (v - tv[tn - 1]) * (tf[tn - 1] - tf[tn - 2]) / (tv[tn - 1] - tv[tn - 2]);
    int64_t lo = 0, hi = tn - 1;
    while (hi - lo > 1) {
        int64_t mid = (lo + hi) / 2;
        if (tv[mid] <= v)
            lo = mid;
        else
            hi = mid;
    }
    return tf[lo] + (v - tv[lo]) * (tf[hi] - tf[lo]) / (tv[hi] - tv[lo]);
}

/* exp(-|q|^delta), the Stribeck bump: from the Hermite table bt (engine.bump_table), else exactly. */
static inline double bump(double q, double delta, const double *bt, const double *bm)
{
    double a = fabs(q);
    if (bm[0] > 0.0) {
        if (!(a < bm[0])) /* beyond the table, or NaN (a diverging run): 0 */
            return 0.0;
        double s = a * bm[1];
        int64_t i = (int64_t)s;
        if (i > BUMP_N - 1)
            i = BUMP_N - 1;
        double t = s - (double)i;
        double u = 1.0 - t;
        const double *g = bt, *dg = bt + (BUMP_N + 1);
        return (1.0 + 2.0 * t) * u * u * g[i] + t * u * u * dg[i]
               + t * t * (3.0 - 2.0 * t) * g[i + 1] - t * t * u * dg[i + 1];
    }
    if (a == 0.0)
        return 1.0;
    return exp(-exp(delta * log(a)));
}

static inline double sat(double x)
{
    if (x >= 1.0)
        return 1.0;
    if (x <= -1.0)
        return -1.0;
    return x;
}

/* Friction force at velocity v (applied: the force without friction, for Karnopp's stick) and
 * the bristle-state derivative *dz. See nestedctl.friction for the models. */
static inline double friction(int64_t code, const double *p, const double *tv, const double *tf, int64_t tn,
                              const double *bt, const double *bm, double v, double applied, double z, double *dz)
{
    *dz = 0.0;
    if (code == CODE_VISCOUS)
        return p[P_SIGMA] * v;
    if (code == CODE_STRIBECK) {
        double level = p[P_FC] + (p[P_FS] - p[P_FC]) * bump(v / p[P_VS], p[P_DELTA], bt, bm);
        double mode = p[P_SIGN];
        if (mode == 0.0) { /* tanh regularized sign; tanh is exactly +-1 in double beyond |x| = 19.1 */
            double x = v / p[P_VEPS];
            double sgn = fabs(x) < TANH_SATURATES ? tanh(x) : copysign(1.0, x);
            return sgn * level + p[P_SIGMA] * v;
        }
        if (mode == 3.0) /* saturated-linear sign clip(v / dv, -1, 1) */
            return sat(v / p[P_VEPS]) * level + p[P_SIGMA] * v;
        if (mode == 1.0 && fabs(v) < p[P_VEPS]) { /* Karnopp stick-slip, band |v| < dv */
            if (fabs(applied) <= p[P_FS])
                return applied;
            return copysign(p[P_FS], applied);
        }
        double s = v == 0.0 ? 0.0 : copysign(1.0, v);
        return s * level + p[P_SIGMA] * v;
    }
    if (code == CODE_TABLE)
        return table_force(tv, tf, tn, v);
    /* LuGre */
    double g = p[P_FC] + (p[P_FS] - p[P_FC]) * bump(v / p[P_VS], p[P_DELTA], bt, bm);
    double d = v - p[P_S0] * fabs(v) * z / g;
    *dz = d;
    return p[P_S0] * z + p[P_S1] * d + p[P_SIGMA] * v;
}

/* For tests and the Python side: the kernel's own friction and bump functions. */
double nc_friction(int64_t code, const double *p, const double *tv, const double *tf, int64_t tn,
                   const double *bt, const double *bm, double v, double applied, double z, double *dz)
{
    return friction(code, p, tv, tf, tn, bt, bm, v, applied, z, dz);
}

void nc_bump(int64_t n, const double *q, double *out, double delta, const double *bt, const double *bm)
{
    for (int64_t i = 0; i < n; i++)
        out[i] = bump(q[i], delta, bt, bm);
}

/* Add the step interval [t0, t1] clipped to the window [w0, w1] to acc[0:4]: trapezoidal rule on
 * e^2 and yr^2, linearly interpolated where the window cuts the interval; maxima of |e| and |u|
 * at the grid points inside the window. */
static inline void accumulate(double *acc, double t0, double t1, double w0, double w1, double e0, double e1,
                              double yr0, double yr1, double u1)
{
    double a = t0 > w0 ? t0 : w0;
    double c = t1 < w1 ? t1 : w1;
    if (c <= a)
        return;
    double dt = t1 - t0;
    double e00 = e0 * e0, e11 = e1 * e1, y00 = yr0 * yr0, y11 = yr1 * yr1;
    double ta = (a - t0) / dt;
    double tc = (c - t0) / dt;
    acc[0] += 0.5 * (c - a) * (2.0 * e00 + (ta + tc) * (e11 - e00));
    acc[1] += 0.5 * (c - a) * (2.0 * y00 + (ta + tc) * (y11 - y00));
    if (t1 <= w1 + 1e-9 * dt) {
        if (fabs(e1) > acc[2])
            acc[2] = fabs(e1);
        if (fabs(u1) > acc[3])
            acc[3] = fabs(u1);
    }
}


/* The block loop is compiled twice on x86-64, for the baseline (SSE2) and for AVX2, and the
 * loader picks one for the CPU (an ifunc): the same IEEE operations either way, so the same
 * figures, twice as many runs per instruction where AVX2 is there. No -march=native needed. */
#if defined(__GNUC__)
#define ALWAYS_INLINE __attribute__((always_inline))
#else
#define ALWAYS_INLINE
#endif
#if defined(__x86_64__) && defined(__has_attribute) && defined(__linux__)
#if __has_attribute(target_clones)
#define MULTIVERSION __attribute__((target_clones("avx2", "default")))
#endif
#endif
#ifndef MULTIVERSION
#define MULTIVERSION
#endif
#define LANE for (int l = 0; l < L; l++)
#define KIND_LANES 0
#define KIND_TANH 1
#define KIND_SAT 2
/* the names of the block code compiled for L lanes: run_block_16, run_block_4, ... */
#define BL(name) BL_(name, L)
#define BL_(name, lanes) BL__(name, lanes)
#define BL__(name, lanes) name##_##lanes

/* The block code, compiled for full blocks of NC_LANES runs, for narrow blocks of NC_NARROW and
 * for a run alone (a group of few runs, e.g. one run per step count, should not pay for 16
 * lanes): this file includes itself once per width, with L defined. */
#define NC_BLOCK_PASS
#define L NC_LANES
#include "_engine.c"
#undef L
#define L NC_NARROW
#include "_engine.c"
#undef L
#define L 1
#include "_engine.c"
#undef L
#undef NC_BLOCK_PASS

/* Integrate steps [k_start, k_stop) of every run in the blocks blocks[0:n_blocks] (each NC_LANES run
 * indices, -1 for an empty lane). A run that has failed, or has done its steps, is left as it is.
 * Returns 0, or -1 if a block's live runs do not share one step count (nothing of that block done). */
int nc_integrate(const nc_batch *B, const int64_t *blocks, int64_t n_blocks, int64_t k_start, int64_t k_stop)
{
    int rc = 0;
    for (int64_t i = 0; i < n_blocks; i++) {
        const int64_t *idx = blocks + i * NC_LANES;
        int used = 0;
        for (int l = 0; l < NC_LANES; l++)
            used += idx[l] >= 0;
        int r = used == 1 && idx[0] >= 0 ? run_block_1(B, idx, k_start, k_stop)
                : used <= NC_NARROW && idx[NC_NARROW] < 0 ? run_block_4(B, idx, k_start, k_stop)
                : run_block_16(B, idx, k_start, k_stop);
        if (r != 0)
            rc = -1;
    }
    return rc;
}

#else /* NC_BLOCK_PASS: the block code for L lanes */

/* The friction data of a block's L lanes. kind: how the block's friction is computed, KIND_LANES lane
 * by lane (any model), or one of the Stribeck signs with the bump from its table, across the lanes. */
typedef struct {
    int kind;
    int64_t code[L];
    const double *p[L];
    const double *tv[L];
    const double *tf[L];
    int64_t tn[L];
    const double *bt[L];
    const double *bm[L];
    /* for the Stribeck kinds: the parameters across the lanes */
    double fc[L], dfs[L], vs[L], veps[L], sigma[L], qmax[L], qinv[L];
} BL(lanes_friction);

static void BL(friction_setup)(BL(lanes_friction) *fr)
{
    int kind = -1;
    for (int l = 0; l < L; l++) {
        const double *p = fr->p[l];
        int k = KIND_LANES;
        if (fr->code[l] == CODE_STRIBECK && fr->bm[l][0] > 0.0)
            k = p[P_SIGN] == 0.0 ? KIND_TANH : p[P_SIGN] == 3.0 ? KIND_SAT : KIND_LANES;
        kind = (kind < 0 || kind == k) ? k : KIND_LANES;
        fr->fc[l] = p[P_FC];
        fr->dfs[l] = p[P_FS] - p[P_FC];
        fr->vs[l] = p[P_VS];
        fr->veps[l] = p[P_VEPS];
        fr->sigma[l] = p[P_SIGMA];
        fr->qmax[l] = fr->bm[l][0];
        fr->qinv[l] = fr->bm[l][1];
    }
    fr->kind = kind;
}

/* out[l] -= coef[l] F(v[l]) and outz[l] = z' (LuGre, when outz): the same arithmetic as friction(), lane by
 * lane or, for the Stribeck kinds, in passes across the lanes that the compiler vectorizes (the table reads
 * and the unsaturated tanh are the only per-lane steps). A coefficient of 1 (the rigid cart) leaves the
 * arithmetic of the force itself unchanged. */
static inline ALWAYS_INLINE void BL(friction_lanes)(const BL(lanes_friction) *restrict fr, const double *restrict v,
                                  double *restrict out, const double *restrict coef, const double *restrict z,
                                  double *restrict outz)
{
    if (fr->kind == KIND_LANES) {
        for (int l = 0; l < L; l++) {
            double dz;
            double f = friction(fr->code[l], fr->p[l], fr->tv[l], fr->tf[l], fr->tn[l], fr->bt[l], fr->bm[l], v[l],
                                out[l] / coef[l], z ? z[l] : 0.0, &dz);
            out[l] -= coef[l] * f;
            if (outz)
                outz[l] = dz;
        }
        return;
    }
    double s[L], g0[L], d0[L], g1[L], d1[L], x[L], sgn[L];
    int idx[L];
    LANE {
        double a = fabs(v[l] / fr->vs[l]);
        s[l] = a < fr->qmax[l] ? a * fr->qinv[l] : -1.0; /* -1: beyond the table (or NaN), the bump is 0 */
    }
    LANE {
        int i = s[l] > 0.0 ? (int)s[l] : 0;
        idx[l] = i < BUMP_N - 1 ? i : BUMP_N - 1;
    }
    for (int l = 0; l < L; l++) {
        const double *g = fr->bt[l], *dg = fr->bt[l] + (BUMP_N + 1);
        int i = idx[l];
        g0[l] = g[i];
        d0[l] = dg[i];
        g1[l] = g[i + 1];
        d1[l] = dg[i + 1];
    }
    LANE {
        double t = s[l] - (double)idx[l];
        double u = 1.0 - t;
        double b = (1.0 + 2.0 * t) * u * u * g0[l] + t * u * u * d0[l] + t * t * (3.0 - 2.0 * t) * g1[l]
                   - t * t * u * d1[l];
        double level = fr->fc[l] + fr->dfs[l] * (s[l] >= 0.0 ? b : 0.0);
        x[l] = v[l] / fr->veps[l];
        sgn[l] = level; /* kept for the pass below */
    }
    if (fr->kind == KIND_SAT) {
        LANE {
            double xs = x[l];
            double c = xs >= 1.0 ? 1.0 : (xs <= -1.0 ? -1.0 : xs);
            out[l] -= coef[l] * (c * sgn[l] + fr->sigma[l] * v[l]);
        }
        return;
    }
    double sg[L];
    LANE sg[l] = copysign(1.0, x[l]);
    for (int l = 0; l < L; l++)
        if (fabs(x[l]) < TANH_SATURATES) /* tanh is exactly +-1 in double beyond |x| = 19.1 */
            sg[l] = tanh(x[l]);
    LANE out[l] -= coef[l] * (sg[l] * sgn[l] + fr->sigma[l] * v[l]);
}

/* The block's shape: what its runs share. */
typedef struct {
    int nx;              /* states in use */
    int nnz;
    int rowstart[NX + 1];
    int cols[NX * NX];
    int n_sites, iv[2], ir[2], iz[2], lugre;
    int uin;             /* 0: M holds everything; 1: u enters through bu (held, or saturated) */
    int sat;             /* continuous, saturated: u = clip(urow X) at each stage */
} BL(shape);

/* out = M x + n r + bu u - friction for the lanes of a block: M as the block's nonzero entries, row i's
 * being k = rowstart[i] .. rowstart[i + 1] - 1 (row-major order, the order of the sums). */
static inline ALWAYS_INLINE void BL(deriv)(const BL(shape) *restrict sh, const double (*restrict vals)[L],
                         const double (*restrict nv)[L], const double (*restrict bu)[L], const double (*restrict ur)[L],
                         const double *restrict umax, const double *restrict uh, const double (*restrict coef)[L],
                         const BL(lanes_friction) *fr, const double (*restrict x)[L], const double *restrict r,
                         double (*restrict out)[L])
{
    const int nx = sh->nx;
    for (int i = 0; i < nx; i++) {
        double o[L];
        LANE o[l] = nv[i][l] * r[l];
        for (int k = sh->rowstart[i]; k < sh->rowstart[i + 1]; k++) {
            const double *restrict xj = x[sh->cols[k]];
            const double *restrict v = vals[k];
            LANE o[l] += v[l] * xj[l];
        }
        LANE out[i][l] = o[l];
    }
    if (sh->uin) {
        double u[L];
        if (sh->sat) {
            LANE u[l] = 0.0;
            for (int i = 0; i < nx; i++)
                LANE u[l] += ur[i][l] * x[i][l];
            LANE u[l] = u[l] > umax[l] ? umax[l] : (u[l] < -umax[l] ? -umax[l] : u[l]);
        } else {
            LANE u[l] = uh[l];
        }
        for (int i = 0; i < nx; i++)
            LANE out[i][l] += bu[i][l] * u[l];
    }
    for (int s = 0; s < sh->n_sites; s++)
        BL(friction_lanes)(fr, x[sh->iv[s]], out[sh->ir[s]], coef[s], sh->lugre ? x[sh->iz[s]] : 0,
                           sh->lugre ? out[sh->iz[s]] : 0);
}

/* Integrate steps [k_start, k_stop) of the runs idx[0:L] (-1: an empty lane). Returns 0, or -1 when
 * the live runs of the block do not share one step count and layout. */
MULTIVERSION static int BL(run_block)(const nc_batch *B, const int64_t *idx, int64_t k_start, int64_t k_stop)
{
    int64_t run[L];
    int live[L], entered[L];
    int64_t first = -1;
    for (int l = 0; l < L; l++) {
        int64_t b = idx[l];
        entered[l] = 0;
        if (b >= 0 && b < B->n_runs && B->status[b] == STATUS_OK && k_start < B->nsteps[b] && k_start < k_stop) {
            if (first < 0)
                first = b;
            else if (B->nsteps[b] != B->nsteps[first])
                return -1;
            for (int j = 0; first != b && j < N_LAYOUT; j++)
                if (B->layout[b * N_LAYOUT + j] != B->layout[first * N_LAYOUT + j])
                    return -1;
            entered[l] = 1;
        }
    }
    if (first < 0)
        return 0;
    for (int l = 0; l < L; l++) {
        run[l] = entered[l] ? idx[l] : first; /* an empty lane repeats a live run; nothing of it is written */
        live[l] = entered[l];
    }
    const int64_t nsteps = B->nsteps[first];
    const int64_t k_end = k_stop < nsteps ? k_stop : nsteps;
    const int64_t n_rec = B->n_rec, rec_every = B->rec_every;
    const int64_t *lay = B->layout + first * N_LAYOUT;
    const int iy = (int)lay[LY_IY], ns = (int)lay[LY_NS], nxc = (int)lay[LY_NXC], delay = (int)lay[LY_DELAY];
    const int velmode = (int)lay[LY_VEL], refmode = (int)lay[LY_REF], imy = (int)lay[LY_IMY];
    const int64_t mevery = lay[LY_MEVERY] > 0 ? lay[LY_MEVERY] : 1;

    /* the nonzero pattern of M over the block, in row-major order; states in use */
    BL(shape) sh;
    sh.n_sites = (int)lay[LY_SITES];
    sh.iv[0] = (int)lay[LY_IV0];
    sh.ir[0] = (int)lay[LY_IR0];
    sh.iz[0] = (int)lay[LY_IZ0];
    sh.iv[1] = (int)lay[LY_IV1];
    sh.ir[1] = (int)lay[LY_IR1];
    sh.iz[1] = (int)lay[LY_IZ1];
    sh.sat = ns == 0 && lay[LY_SAT] != 0;
    sh.uin = ns > 0 || sh.sat;
    sh.lugre = 0;
    int nx = 2;
    for (int l = 0; l < L; l++)
        if (B->fcode[run[l]] == CODE_LUGRE)
            sh.lugre = 1;
    for (int s = 0; s < sh.n_sites; s++) {
        int m = sh.iv[s] > sh.ir[s] ? sh.iv[s] : sh.ir[s];
        if (sh.lugre && sh.iz[s] > m)
            m = sh.iz[s];
        if (m + 1 > nx)
            nx = m + 1;
    }
    if (iy + 1 > nx)
        nx = iy + 1;
    if (imy + 1 > nx)
        nx = imy + 1;
    double vals[NX * NX][L];
    double nv[NX][L], bu[NX][L], ur[NX][L], x3r[NX][L], fbr[NX][L], coef[2][L];
    int nnz = 0;
    for (int i = 0; i < NX; i++) {
        sh.rowstart[i] = nnz;
        for (int j = 0; j < NX; j++) {
            int any = 0;
            LANE any |= B->M[(run[l] * NX + i) * NX + j] != 0.0;
            if (any) {
                sh.cols[nnz] = j;
                LANE vals[nnz][l] = B->M[(run[l] * NX + i) * NX + j];
                nnz++;
                if (i + 1 > nx)
                    nx = i + 1;
                if (j + 1 > nx)
                    nx = j + 1;
            }
        }
        int any = 0;
        LANE any |= B->nvec[run[l] * NX + i] != 0.0;
        LANE any |= sh.uin && B->bu[run[l] * NX + i] != 0.0;
        LANE any |= sh.sat && B->urow[run[l] * NX + i] != 0.0;
        if (any && i + 1 > nx)
            nx = i + 1;
    }
    sh.rowstart[NX] = nnz;
    sh.nnz = nnz;
    sh.nx = nx;
    for (int i = 0; i < NX; i++) {
        LANE nv[i][l] = B->nvec[run[l] * NX + i];
        LANE bu[i][l] = B->bu[run[l] * NX + i];
        LANE ur[i][l] = B->urow[run[l] * NX + i];
        LANE x3r[i][l] = B->x3row[run[l] * NX + i];
        LANE fbr[i][l] = B->fbrow[run[l] * NX + i];
    }
    for (int s = 0; s < 2; s++)
        LANE coef[s][l] = B->coef[run[l] * 2 + s];
    double umax[L], dac[L], qpos[L], vfa[L], noy[L], nov[L], Ts[L];
    int imv = 1, noisy = 0;
    for (int l = 0; l < L; l++) {
        const double *hw = B->hw + run[l] * N_HW;
        umax[l] = hw[HW_UMAX];
        dac[l] = hw[HW_DAC];
        qpos[l] = hw[HW_QPOS];
        vfa[l] = hw[HW_VFA];
        noy[l] = hw[HW_NY];
        nov[l] = hw[HW_NV];
        Ts[l] = hw[HW_T];
        imv = (int)hw[HW_IMV];
        noisy |= noy[l] != 0.0 || nov[l] != 0.0;
    }
    /* the sampled controller */
    double cA[NC][NC][L], cB[NC][3][L], cC[3][NC][L], cD[3][3][L], xc[NC][L];
    if (ns > 0) {
        for (int i = 0; i < NC; i++) {
            for (int j = 0; j < NC; j++)
                LANE cA[i][j][l] = B->cA[(run[l] * NC + i) * NC + j];
            for (int j = 0; j < 3; j++)
                LANE cB[i][j][l] = B->cB[(run[l] * NC + i) * 3 + j];
            LANE xc[i][l] = B->xcs[run[l] * NC + i];
        }
        for (int i = 0; i < 3; i++) {
            for (int j = 0; j < NC; j++)
                LANE cC[i][j][l] = B->cC[(run[l] * 3 + i) * NC + j];
            for (int j = 0; j < 3; j++)
                LANE cD[i][j][l] = B->cD[(run[l] * 3 + i) * 3 + j];
        }
    }
    uint64_t rng[L];
    LANE rng[l] = B->rng[run[l]];
    BL(lanes_friction) fr;
    for (int l = 0; l < L; l++) {
        int64_t b = run[l];
        fr.code[l] = B->fcode[b];
        fr.p[l] = B->fpar + b * N_PAR;
        fr.tv[l] = B->tv + b * B->tmax;
        fr.tf[l] = B->tf + b * B->tmax;
        fr.tn[l] = B->tn[b];
        fr.bt[l] = B->bump + B->bump_idx[b] * 2 * (BUMP_N + 1);
        fr.bm[l] = B->bump_meta + B->bump_idx[b] * 2;
    }
    BL(friction_setup)(&fr);
    double ph[NY - 2][NY][L];
    for (int i = 0; i < NY - 2; i++)
        for (int j = 0; j < NY; j++)
            LANE ph[i][j][l] = B->phi[(run[l] * NY + i) * NY + j];
    const double *rt[L], *yt[L];
    for (int l = 0; l < L; l++) {
        rt[l] = refmode ? B->rtab + B->rt_idx[run[l]] * B->rt_len : 0;
        yt[l] = refmode ? B->yrtab + B->yt_idx[run[l]] * B->yt_len : 0;
    }

    double x[NX][L], xt[NX][L], k1[NX][L], k2[NX][L], k3[NX][L], k4[NX][L], yrs[NY][L], yrn[NY][L];
    double A[L], w[L], hb[L], half_h[L], sixth_h[L], sh_[L], chh[L], s0[L], c0[L], e_prev[L], yr_prev[L];
    double w_first[L], w_last[L], uh[L], un[L], ymp[L], vf[L], wv[3][L];
    for (int i = 0; i < NX; i++)
        LANE x[i][l] = B->xs[run[l] * NX + i];
    for (int i = 0; i < NY; i++)
        LANE yrs[i][l] = B->ys[run[l] * NY + i];
    for (int l = 0; l < L; l++) {
        int64_t b = run[l];
        const double *cy = B->carry + b * N_CARRY;
        A[l] = B->amp[b];
        w[l] = B->omega[b];
        hb[l] = B->h[b];
        half_h[l] = 0.5 * hb[l];
        sixth_h[l] = hb[l] / 6.0;
        /* r(t) = A sin(w t) at the stage times by rotation (exact sin/cos every RESYNC steps) */
        sh_[l] = sin(0.5 * w[l] * hb[l]);
        chh[l] = cos(0.5 * w[l] * hb[l]);
        s0[l] = cy[C_SIN];
        c0[l] = cy[C_COS];
        e_prev[l] = cy[C_E];
        yr_prev[l] = cy[C_YR];
        uh[l] = cy[C_UH];
        un[l] = cy[C_UN];
        ymp[l] = cy[C_YMP];
        vf[l] = cy[C_VF];
        for (int j = 0; j < 3; j++)
            wv[j][l] = cy[C_W + j];
        w_first[l] = B->wprev[b];
        w_last[l] = B->wlast[b];
    }
    double r0[L], rh[L], r1[L], s1[L], c1[L];
    LANE s1[l] = c1[l] = 0.0;
    int n_live = 0;
    LANE n_live += live[l];

    for (int64_t k = k_start; k < k_end && n_live > 0; k++) {
        if (refmode == 0) {
            if (k % RESYNC == 0) {
                for (int l = 0; l < L; l++) {
                    double t0 = (double)k * hb[l];
                    s0[l] = sin(w[l] * t0);
                    c0[l] = cos(w[l] * t0);
                }
            }
            LANE {
                double s_h = s0[l] * chh[l] + c0[l] * sh_[l];
                double c_h = c0[l] * chh[l] - s0[l] * sh_[l];
                s1[l] = s_h * chh[l] + c_h * sh_[l];
                c1[l] = c_h * chh[l] - s_h * sh_[l];
                r0[l] = A[l] * s0[l];
                rh[l] = A[l] * s_h;
                r1[l] = A[l] * s1[l];
                s0[l] = s1[l];
                c0[l] = c1[l];
            }
        } else {
            for (int l = 0; l < L; l++) { /* the step's start, midpoint and end (the end's left limit at a jump) */
                r0[l] = rt[l][3 * k];
                rh[l] = rt[l][3 * k + 1];
                r1[l] = rt[l][3 * k + 2];
            }
        }
        if (ns > 0 && k % ns == 0) { /* a sample: measure, run the controller, hold its output */
            for (int l = 0; l < L; l++) {
                double ny = 0.0, nvv = 0.0;
                if (noisy)
                    normal_pair(&rng[l], &ny, &nvv);
                double y = x[imy][l] + noy[l] * ny, v = x[imv][l]; /* noise, then the encoder's rounding */
                double ym = qpos[l] > 0.0 ? qpos[l] * floor(y / qpos[l] + 0.5) : y;
                double vm;
                if (velmode == 0) {
                    vm = v + nov[l] * nvv;
                } else {
                    double d = (ym - ymp[l]) / Ts[l];
                    if (velmode == 1) {
                        vm = d;
                    } else {
                        vf[l] = vfa[l] * vf[l] + (1.0 - vfa[l]) * d;
                        vm = vf[l];
                    }
                }
                ymp[l] = ym;
                wv[0][l] = r0[l];
                wv[1][l] = ym;
                wv[2][l] = vm;
            }
            double u[L], xn[NC][L];
            LANE u[l] = cD[0][0][l] * wv[0][l] + cD[0][1][l] * wv[1][l] + cD[0][2][l] * wv[2][l];
            for (int j = 0; j < nxc; j++)
                LANE u[l] += cC[0][j][l] * xc[j][l];
            for (int i = 0; i < nxc; i++) {
                LANE xn[i][l] = cB[i][0][l] * wv[0][l] + cB[i][1][l] * wv[1][l] + cB[i][2][l] * wv[2][l];
                for (int j = 0; j < nxc; j++)
                    LANE xn[i][l] += cA[i][j][l] * xc[j][l];
            }
            for (int i = 0; i < nxc; i++)
                LANE xc[i][l] = xn[i][l];
            LANE {
                double q = u[l] > umax[l] ? umax[l] : (u[l] < -umax[l] ? -umax[l] : u[l]);
                if (dac[l] > 0.0) {
                    q = dac[l] * floor(q / dac[l] + 0.5);
                    q = q > umax[l] ? umax[l] : (q < -umax[l] ? -umax[l] : q);
                }
                if (delay) {
                    uh[l] = un[l];
                    un[l] = q;
                } else {
                    uh[l] = q;
                }
            }
        }
        /* the four RK4 stages: k_s = f(x + c_s h k_{s-1}, r at the stage time), one loop so that the
         * stage code is compiled once */
        double (*ks[4])[L] = {k1, k2, k3, k4};
        const double *rs[4] = {r0, rh, rh, r1};
        const double *cs[3] = {half_h, half_h, hb};
        for (int st = 0; st < 4; st++) {
            const double (*in)[L] = st == 0 ? (const double (*)[L])x : (const double (*)[L])xt;
            BL(deriv)(&sh, (const double (*)[L])vals, (const double (*)[L])nv, (const double (*)[L])bu,
                      (const double (*)[L])ur, umax, uh, (const double (*)[L])coef, &fr, in, rs[st], ks[st]);
            if (st < 3) {
                const double *c = cs[st];
                double (*kp)[L] = ks[st];
                for (int i = 0; i < nx; i++)
                    LANE xt[i][l] = x[i][l] + c[l] * kp[i][l];
            }
        }
        for (int i = 0; i < nx; i++)
            LANE x[i][l] += sixth_h[l] * (k1[i][l] + 2.0 * k2[i][l] + 2.0 * k3[i][l] + k4[i][l]);
        if (k % CHECK_EVERY == 0 || k == nsteps - 1) {
            for (int l = 0; l < L; l++) {
                if (!live[l])
                    continue;
                int64_t st = STATUS_OK;
                for (int i = 0; i < nx; i++) {
                    if (!isfinite(x[i][l]))
                        st = STATUS_NONFINITE;
                    else if (fabs(x[i][l]) > EXPLODE_LIMIT)
                        st = STATUS_EXPLODED;
                }
                for (int i = 0; ns > 0 && i < nxc; i++) {
                    if (!isfinite(xc[i][l]))
                        st = STATUS_NONFINITE;
                    else if (st == STATUS_OK && fabs(xc[i][l]) > EXPLODE_LIMIT)
                        st = STATUS_EXPLODED;
                }
                if (st != STATUS_OK) {
                    B->status[run[l]] = st;
                    B->fail_step[run[l]] = k + 1;
                    live[l] = 0;
                    n_live--;
                }
            }
        }
        double e1v[L], yr1v[L];
        if (refmode == 0) {
            /* exact reference model step; the sine generator (last two states) is rotated exactly */
            for (int i = 0; i < NY - 2; i++) {
                LANE yrn[i][l] = 0.0;
                for (int j = 0; j < NY; j++)
                    LANE yrn[i][l] += ph[i][j][l] * yrs[j][l];
            }
            for (int i = 0; i < NY - 2; i++)
                LANE yrs[i][l] = yrn[i][l];
            LANE yrs[NY - 2][l] = s1[l];
            LANE yrs[NY - 1][l] = c1[l];
            LANE yr1v[l] = yrs[0][l];
        } else {
            for (int l = 0; l < L; l++)
                yr1v[l] = yt[l][k + 1];
        }
        LANE e1v[l] = yr1v[l] - x[iy][l];
        const int recording = n_rec > 0 && (k + 1) % rec_every == 0;
        const int metric = (k + 1) % mevery == 0;
        int need = recording;
        LANE need |= metric && (double)(k + 1) * hb[l] > w_first[l];
        for (int l = 0; need && l < L; l++) { /* the metric windows and recording: the last periods only */
            double t1 = (double)(k + 1) * hb[l];
            double yr1 = yr1v[l];
            double e1 = e1v[l];
            int in_window = metric && t1 > w_first[l];
            if (live[l] && (in_window || recording)) {
                int64_t b = run[l];
                double t0 = (double)(k + 1 - mevery) * hb[l];
                double u1 = 0.0;
                if (ns > 0) {
                    u1 = uh[l];
                } else {
                    for (int i = 0; i < nx; i++)
                        u1 += ur[i][l] * x[i][l];
                    if (sh.sat)
                        u1 = u1 > umax[l] ? umax[l] : (u1 < -umax[l] ? -umax[l] : u1);
                }
                if (in_window) {
                    accumulate(B->acc + b * N_ACC, t0, t1, w_last[l], INFINITY, e_prev[l], e1, yr_prev[l], yr1, u1);
                    accumulate(B->acc + b * N_ACC + 4, t0, t1, w_first[l], w_last[l], e_prev[l], e1, yr_prev[l],
                               yr1, u1);
                }
                if (recording) {
                    int64_t j = (k + 1) / rec_every;
                    if (j < n_rec) {
                        double x3 = 0.0, fb = 0.0;
                        if (ns > 0) {
                            for (int i = 0; i < 3; i++) {
                                x3 += cD[1][i][l] * wv[i][l];
                                fb += cD[2][i][l] * wv[i][l];
                            }
                            for (int i = 0; i < nxc; i++) {
                                x3 += cC[1][i][l] * xc[i][l];
                                fb += cC[2][i][l] * xc[i][l];
                            }
                        } else {
                            for (int i = 0; i < nx; i++) {
                                x3 += x3r[i][l] * x[i][l];
                                fb += fbr[i][l] * x[i][l];
                            }
                        }
                        double *rc = B->rec + b * N_CH * n_rec;
                        rc[CH_R * n_rec + j] = r1[l];
                        rc[CH_Y * n_rec + j] = x[iy][l];
                        rc[CH_YR * n_rec + j] = yr1;
                        rc[CH_U * n_rec + j] = u1;
                        rc[CH_X3 * n_rec + j] = x3;
                        rc[CH_X3FB * n_rec + j] = fb;
                        rc[CH_YM * n_rec + j] = ns > 0 ? wv[1][l] : x[imy][l];
                    }
                }
            }
        }
        if (metric) {
            LANE {
                e_prev[l] = e1v[l];
                yr_prev[l] = yr1v[l];
            }
        }
    }
    for (int l = 0; l < L; l++) {
        if (!entered[l])
            continue;
        int64_t b = run[l];
        double *cy = B->carry + b * N_CARRY;
        for (int i = 0; i < NX; i++)
            B->xs[b * NX + i] = x[i][l];
        for (int i = 0; i < NY; i++)
            B->ys[b * NY + i] = yrs[i][l];
        for (int i = 0; ns > 0 && i < NC; i++)
            B->xcs[b * NC + i] = xc[i][l];
        B->rng[b] = rng[l];
        cy[C_SIN] = s0[l];
        cy[C_COS] = c0[l];
        cy[C_E] = e_prev[l];
        cy[C_YR] = yr_prev[l];
        cy[C_UH] = uh[l];
        cy[C_UN] = un[l];
        cy[C_YMP] = ymp[l];
        cy[C_VF] = vf[l];
        for (int j = 0; j < 3; j++)
            cy[C_W + j] = wv[j][l];
    }
    return 0;
}

#endif
