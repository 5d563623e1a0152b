/* The benchmark's reference: the benchmark's loop written in C for this one case, as fast as the
 * compiler makes it (issue 12's "C limit"), to print the kernel's speed as a share of it.
 *
 * The loop: the rigid cart under a continuous controller, NXR = 6 states (x1, x2, xa, x3, o1, o2),
 * dense M; the Stribeck friction with the saturated-linear sign (sign 3) or the tanh sign (sign 0),
 *     F(v) = clip(v / dv, -1, 1) (Fc + (Fs - Fc) g(v / vs)) + sigma v,
 *     F(v) = tanh(v / v_eps) (Fc + (Fs - Fc) g(v / vs)) + sigma v,
 * g from the kernel's Hermite table (engine.bump_table), tanh(x) taken as copysign(1, x) where
 * |x| >= TANH_SATURATES (the kernel's skip: the same double; the threshold is the kernel's, passed by
 * ref_kernel.py from nestedctl/_engine_layout.py); r = A sin(w t) by rotation; the exact
 * reference-model step phi; e^2 and yr^2 accumulated over the last two periods (trapezoidal rule,
 * the windows' grid points only: no partial interval). RK4, a fixed step. NOT nestedctl's kernel:
 * no layouts, no sampled controller, no divergence handling beyond a final finiteness flag, one
 * friction model; compiled by benchmarks/bench_sim.py with -O3 -march=native (and -ffast-math for
 * the "fast" build), so it is what this loop costs with nothing general around it.
 */
#include <math.h>
#include <stdint.h>

#define NXR 6
#define NY 6
#define LANES 16
#define BUMP_N 4096
#ifndef TANH_SATURATES
#error "TANH_SATURATES: ref_kernel.py passes the kernel's"
#endif
#define SIGN_TANH 0
#define SIGN_SAT 3

typedef struct {
    int64_t n;             /* runs */
    const double *M;       /* (n, NXR, NXR) */
    const double *nvec;    /* (n, NXR) */
    const double *fr;      /* (n, 5): Fc, Fs - Fc, 1 / vs, 1 / dv (1 / v_eps), sigma */
    const double *bump;    /* (2, BUMP_N + 1) one table for every run */
    double qmax, qinv;
    const double *phi;     /* (n, NY, NY) */
    const double *amp, *omega, *h, *wprev, *wlast;
    int64_t nsteps;        /* the same for every run */
    double *acc;           /* (n, 4): e^2 last, yr^2 last, e^2 previous, yr^2 previous */
    int64_t *finite;       /* (n,) */
    int64_t sign;          /* SIGN_SAT or SIGN_TANH, the same for every run */
} ref_batch;

static inline double fric(int tanh_sign, double v, double fc, double dfs, double ivs, double idv, double sg,
                          const double *g, const double *dg, double qmax, double qinv)
{
    double a = fabs(v * ivs);
    double b = 0.0;
    if (a < qmax) {
        double s = a * qinv;
        int i = (int)s;
        i = i < BUMP_N - 1 ? i : BUMP_N - 1;
        double t = s - (double)i, u = 1.0 - t;
        b = (1.0 + 2.0 * t) * u * u * g[i] + t * u * u * dg[i] + t * t * (3.0 - 2.0 * t) * g[i + 1]
            - t * t * u * dg[i + 1];
    }
    double x = v * idv;
    double c = tanh_sign ? (fabs(x) < TANH_SATURATES ? tanh(x) : copysign(1.0, x))
                         : x > 1.0 ? 1.0 : (x < -1.0 ? -1.0 : x);
    return c * (fc + dfs * b) + sg * v;
}

/* the block loop, inlined twice so that each sign's is compiled on its own (no test per step) */
static inline __attribute__((always_inline)) void ref_blocks(const ref_batch *B, int64_t lo, int64_t hi,
                                                             const double *g, const double *dg, int tanh_sign)
{
    for (int64_t b0 = lo; b0 < hi; b0 += LANES) {
        double M[NXR][NXR][LANES], nv[NXR][LANES], ph[NY - 2][NY][LANES];
        double fc[LANES], dfs[LANES], ivs[LANES], idv[LANES], sg[LANES];
        double x[NXR][LANES], xt[NXR][LANES], k[4][NXR][LANES], y[NY][LANES], yn[NY][LANES];
        double A[LANES], hh[LANES], sh[LANES], ch[LANES], s0[LANES], c0[LANES], wp[LANES], wl[LANES];
        double acc[4][LANES], ep[LANES], yp[LANES];
        for (int l = 0; l < LANES; l++) {
            int64_t r = b0 + l;
            for (int i = 0; i < NXR; i++) {
                for (int j = 0; j < NXR; j++)
                    M[i][j][l] = B->M[(r * NXR + i) * NXR + j];
                nv[i][l] = B->nvec[r * NXR + i];
                x[i][l] = 0.0;
            }
            for (int i = 0; i < NY - 2; i++)
                for (int j = 0; j < NY; j++)
                    ph[i][j][l] = B->phi[(r * NY + i) * NY + j];
            fc[l] = B->fr[r * 5];
            dfs[l] = B->fr[r * 5 + 1];
            ivs[l] = B->fr[r * 5 + 2];
            idv[l] = B->fr[r * 5 + 3];
            sg[l] = B->fr[r * 5 + 4];
            A[l] = B->amp[r];
            hh[l] = B->h[r];
            sh[l] = sin(0.5 * B->omega[r] * hh[l]);
            ch[l] = cos(0.5 * B->omega[r] * hh[l]);
            s0[l] = 0.0;
            c0[l] = 1.0;
            for (int i = 0; i < NY; i++)
                y[i][l] = 0.0;
            y[NY - 1][l] = 1.0;
            wp[l] = B->wprev[r];
            wl[l] = B->wlast[r];
            for (int i = 0; i < 4; i++)
                acc[i][l] = 0.0;
            ep[l] = yp[l] = 0.0;
        }
        for (int64_t n = 0; n < B->nsteps; n++) {
            double r0[LANES], rh[LANES], r1[LANES], s1[LANES], c1[LANES];
            for (int l = 0; l < LANES; l++) {
                double s_h = s0[l] * ch[l] + c0[l] * sh[l], c_h = c0[l] * ch[l] - s0[l] * sh[l];
                s1[l] = s_h * ch[l] + c_h * sh[l];
                c1[l] = c_h * ch[l] - s_h * sh[l];
                r0[l] = A[l] * s0[l];
                rh[l] = A[l] * s_h;
                r1[l] = A[l] * s1[l];
                s0[l] = s1[l];
                c0[l] = c1[l];
            }
            for (int st = 0; st < 4; st++) {
                const double (*in)[LANES] = st == 0 ? (const double (*)[LANES])x : (const double (*)[LANES])xt;
                const double *rr = st == 0 ? r0 : st == 3 ? r1 : rh;
                for (int i = 0; i < NXR; i++)
                    for (int l = 0; l < LANES; l++) {
                        double o = nv[i][l] * rr[l];
                        for (int j = 0; j < NXR; j++)
                            o += M[i][j][l] * in[j][l];
                        k[st][i][l] = o;
                    }
                for (int l = 0; l < LANES; l++)
                    k[st][1][l] -= fric(tanh_sign, in[1][l], fc[l], dfs[l], ivs[l], idv[l], sg[l], g, dg, B->qmax, B->qinv);
                if (st < 3)
                    for (int i = 0; i < NXR; i++)
                        for (int l = 0; l < LANES; l++)
                            xt[i][l] = x[i][l] + (st == 2 ? hh[l] : 0.5 * hh[l]) * k[st][i][l];
            }
            for (int i = 0; i < NXR; i++)
                for (int l = 0; l < LANES; l++)
                    x[i][l] += hh[l] / 6.0 * (k[0][i][l] + 2.0 * k[1][i][l] + 2.0 * k[2][i][l] + k[3][i][l]);
            for (int i = 0; i < NY - 2; i++)
                for (int l = 0; l < LANES; l++) {
                    double o = 0.0;
                    for (int j = 0; j < NY; j++)
                        o += ph[i][j][l] * y[j][l];
                    yn[i][l] = o;
                }
            for (int l = 0; l < LANES; l++) {
                for (int i = 0; i < NY - 2; i++)
                    y[i][l] = yn[i][l];
                y[NY - 2][l] = s1[l];
                y[NY - 1][l] = c1[l];
                double t = (double)(n + 1) * hh[l], e = y[0][l] - x[0][l], yr = y[0][l];
                double de = 0.5 * hh[l] * (ep[l] * ep[l] + e * e), dy = 0.5 * hh[l] * (yp[l] * yp[l] + yr * yr);
                int last = t > wl[l] + 0.5 * hh[l], prev = !last && t > wp[l] + 0.5 * hh[l];
                acc[0][l] += last ? de : 0.0;
                acc[1][l] += last ? dy : 0.0;
                acc[2][l] += prev ? de : 0.0;
                acc[3][l] += prev ? dy : 0.0;
                ep[l] = e;
                yp[l] = yr;
            }
        }
        for (int l = 0; l < LANES; l++) {
            int64_t r = b0 + l;
            int ok = 1;
            for (int i = 0; i < NXR; i++)
                ok &= fabs(x[i][l]) < 1e6;
            B->finite[r] = ok;
            for (int i = 0; i < 4; i++)
                B->acc[r * 4 + i] = acc[i][l];
        }
    }
}

/* runs [lo, hi) in blocks of LANES (hi - lo a multiple of LANES) */
void ref_run(const ref_batch *B, int64_t lo, int64_t hi)
{
    const double *g = B->bump, *dg = B->bump + BUMP_N + 1;
    if (B->sign == SIGN_TANH)
        ref_blocks(B, lo, hi, g, dg, 1);
    else
        ref_blocks(B, lo, hi, g, dg, 0);
}
