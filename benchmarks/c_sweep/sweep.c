/* An independent C implementation of the engine's single-sweep RK4 step (kernels/sweep.py),
 * deterministic (sigma = 0), no delay (tau = 0), no window sums, for one question: what does an
 * optimising C compiler (gcc -O3 -march=native) make of the same algorithm on this machine?
 *
 * Not part of the package; compiled and run by benchmarks/c_sweep_probe.py, which checks that it
 * gives the engine's bits and times it side by side with the engine.
 *
 * Same expressions, in the same order, as model/equations.drift and kernels/rk4 (the fused
 * multiply-adds are C99 fma(); compile with -ffp-contract=off so that gcc adds no others), and the
 * same sweep as _sweep_step: at position i, stage 1 on row i, stage 2 on i-1, stage 3 on i-2,
 * stage 4 on i-3, the state updated in place, the wrap rows kept in slot 4 of the rings.
 *
 * L is a compile-time constant (-DLL=64), as in the engine's kernels_for copies.
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#ifndef LL
#define LL 64
#endif
#define L LL
#define RW (L + 2 + 30)     /* ring row: halo column, L sites, halo column, padding */
#define NR 5                /* ring slots 0..3 by row & 3, slot 4 for the wrap */
#define WRAP 4

enum { P_A, P_OMEGA, P_EPS, P_K, P_VPR, P_CR, P_D, P_GAMMA, P_VT, P_DT, P_SIGMA, P_VMAX };

typedef struct {
    double R0[NR][RW], R1[NR][RW], R2[NR][RW], R3[NR][RW];
    /* site-local stage values and accumulators: sg, sp, sm, aV, ag, ap, am */
    double loc[4][7][L + 8];
} work_t;

static inline int mod(int a, int n) { int r = a % n; return r < 0 ? r + n : r; }

#define LAP(R, om, o, oq, x) fma(-4.0, R[o][(x) + 1], (R[om][(x) + 1] + R[oq][(x) + 1]) + (R[o][(x)] + R[o][(x) + 2]))

/* drift of Eq. (1): model.equations.drift */
#define DRIFT(V, G, P, M, lap, npc, cg)                                                        \
    double cubic = (V) * fma((V), fma(-A, (V), A1w), Aw);                                     \
    double dV = (cubic - ((G) + (M))) + fma(D, (lap), (npc) * ((P) - (V)));                    \
    double dg = eps * ((V) - (G));                                                             \
    double dVp = fma(Cr, (V), fma(-KCr, (P), KVpR));                                           \
    double dmu = (cg) * fma(alpha, (V) - VT, -(M));

static void halo(double *row) { row[0] = row[L]; row[L + 1] = row[1]; }

/* one step of one member, in place; returns the first bad flat site or -1 */
static int64_t step(double *restrict V, double *restrict g, double *restrict Vp, double *restrict mu,
                    const double *restrict npb, const double *restrict cb, work_t *restrict w,
                    double alpha, const double *restrict prm)
{
    const double A = prm[P_A], Cr = prm[P_CR], K = prm[P_K], D = prm[P_D], eps = prm[P_EPS];
    const double A1w = A * (1.0 + prm[P_OMEGA]), Aw = -A * prm[P_OMEGA];
    const double KCr = K + Cr, KVpR = K * prm[P_VPR];
    const double VT = prm[P_VT], vmax = prm[P_VMAX], h = prm[P_DT];
    const double half = 0.5 * h, h6 = h / 6.0;
    double (*R0)[RW] = w->R0, (*R1)[RW] = w->R1, (*R2)[RW] = w->R2, (*R3)[RW] = w->R3;
    int64_t bad = -1;
    for (int r = -4; r < -2; r++) {
        int o = r & 3, yy = mod(r, L);
        memcpy(&R0[o][1], &V[yy * L], L * sizeof(double));
        halo(R0[o]);
    }
    for (int i = -3; i < L + 3; i++) {
        int r = i;
        if (r <= L - 1) {  /* stage 1 on row r */
            int oq = (r + 1) & 3;
            if (r + 1 == L) {
                memcpy(R0[oq], R0[WRAP], (L + 2) * sizeof(double));
            } else {
                memcpy(&R0[oq][1], &V[mod(r + 1, L) * L], L * sizeof(double));
                halo(R0[oq]);
                if (r + 1 == 0) memcpy(R0[WRAP], R0[oq], (L + 2) * sizeof(double));
            }
            int y = mod(r, L), o = r & 3, om = (r - 1) & 3;
            double *restrict lo = &w->loc[o][0][0];
            const double *restrict gy = g + y * L, *restrict py = Vp + y * L, *restrict my = mu + y * L;
            const double *restrict ny = npb + y * L, *restrict cy = cb + y * L;
            for (int x = 0; x < L; x++) {
                double v = R0[o][x + 1];
                double lap = LAP(R0, om, o, oq, x);
                double G = gy[x], P = py[x], M = my[x];
                DRIFT(v, G, P, M, lap, ny[x], cy[x])
                lo[3 * (L + 8) + x] = dV; lo[4 * (L + 8) + x] = dg;
                lo[5 * (L + 8) + x] = dVp; lo[6 * (L + 8) + x] = dmu;
                R1[o][x + 1] = fma(half, dV, v);
                lo[0 * (L + 8) + x] = fma(half, dg, G);
                lo[1 * (L + 8) + x] = fma(half, dVp, P);
                lo[2 * (L + 8) + x] = fma(half, dmu, M);
            }
            halo(R1[o]);
            if (r == 0) memcpy(R1[WRAP], R1[0], (L + 2) * sizeof(double));
        }
        for (int s = 2; s <= 3; s++) {  /* stages 2 and 3 on rows i - 1, i - 2 */
            r = i - s + 1;
            if (r < -(4 - s) || r > L - 1) continue;
            double (*Ri)[RW] = s == 2 ? R1 : R2, (*Ro)[RW] = s == 2 ? R2 : R3;
            double coef = s == 2 ? half : h;
            int y = mod(r, L), o = r & 3, om = (r - 1) & 3;
            int oq = r == L - 1 ? WRAP : (r + 1) & 3;
            double *restrict lo = &w->loc[o][0][0];
            const double *restrict vy = V + y * L, *restrict gy = g + y * L, *restrict py = Vp + y * L;
            const double *restrict my = mu + y * L, *restrict ny = npb + y * L, *restrict cy = cb + y * L;
            for (int x = 0; x < L; x++) {
                double v = Ri[o][x + 1];
                double lap = LAP(Ri, om, o, oq, x);
                double G = lo[0 * (L + 8) + x], P = lo[1 * (L + 8) + x], M = lo[2 * (L + 8) + x];
                DRIFT(v, G, P, M, lap, ny[x], cy[x])
                lo[3 * (L + 8) + x] = lo[3 * (L + 8) + x] + 2.0 * dV;
                lo[4 * (L + 8) + x] = lo[4 * (L + 8) + x] + 2.0 * dg;
                lo[5 * (L + 8) + x] = lo[5 * (L + 8) + x] + 2.0 * dVp;
                lo[6 * (L + 8) + x] = lo[6 * (L + 8) + x] + 2.0 * dmu;
                Ro[o][x + 1] = fma(coef, dV, vy[x]);
                lo[0 * (L + 8) + x] = fma(coef, dg, gy[x]);
                lo[1 * (L + 8) + x] = fma(coef, dVp, py[x]);
                lo[2 * (L + 8) + x] = fma(coef, dmu, my[x]);
            }
            halo(Ro[o]);
            if (r == 0) memcpy(Ro[WRAP], Ro[0], (L + 2) * sizeof(double));
        }
        r = i - 3;  /* stage 4 and finish on row r */
        if (r < 0) continue;
        {
            int y = r, o = r & 3, om = (r - 1) & 3;
            int oq = r == L - 1 ? WRAP : (r + 1) & 3;
            const double *restrict lo = &w->loc[o][0][0];
            double *restrict vy = V + y * L, *restrict gy = g + y * L, *restrict py = Vp + y * L;
            double *restrict my = mu + y * L;
            const double *restrict ny = npb + y * L, *restrict cy = cb + y * L;
            int nb = 0;
            for (int x = 0; x < L; x++) {
                double v = R3[o][x + 1];
                double lap = LAP(R3, om, o, oq, x);
                double G = lo[0 * (L + 8) + x], P = lo[1 * (L + 8) + x], M = lo[2 * (L + 8) + x];
                DRIFT(v, G, P, M, lap, ny[x], cy[x])
                double vn = fma(h6, lo[3 * (L + 8) + x] + dV, vy[x]);
                vy[x] = vn;
                gy[x] = fma(h6, lo[4 * (L + 8) + x] + dg, gy[x]);
                py[x] = fma(h6, lo[5 * (L + 8) + x] + dVp, py[x]);
                my[x] = fma(h6, lo[6 * (L + 8) + x] + dmu, my[x]);
                nb += fabs(vn) < vmax ? 0 : 1;
            }
            if (nb > 0 && bad < 0) {
                for (int x = 0; x < L; x++)
                    if (!(fabs(vy[x]) < vmax)) { bad = (int64_t)y * L + x; break; }
            }
        }
    }
    return bad;
}


/* The local chain of one RK4 stage for (g, Vp, mu) at input V (derivatives of model.equations.drift) */
#define LOCAL(V, G, P, M, cg, al, kg, kp, km)                                                 \
    double kg = eps * ((V) - (G));                                                             \
    double kp = fma(Cr, (V), fma(-KCr, (P), KVpR));                                            \
    double km = (cg) * fma((al), (V) - VT, -(M));

/* dV of model.equations.drift */
#define DV(V, G, P, M, lap, npc)                                                               \
    (((V) * fma((V), fma(-A, (V), A1w), Aw) - ((G) + (M))) + fma(D, (lap), (npc) * ((P) - (V))))

/* Variant "recompute": the same values, bit for bit, but the stage values of the site-local
 * variables (g, Vp, mu) and their accumulators are not carried from stage to stage in rings: stage
 * k recomputes them from the old state and the V stage inputs V_1 (the old V), V_2, V_3 (the
 * centres of rings R1, R2), which are in memory anyway. Only aV is carried. */
static int64_t step_rc(double *restrict V, double *restrict g, double *restrict Vp, double *restrict mu,
                       const double *restrict npb, const double *restrict cb, work_t *restrict w,
                       double alpha, const double *restrict prm)
{
    const double A = prm[P_A], Cr = prm[P_CR], K = prm[P_K], D = prm[P_D], eps = prm[P_EPS];
    const double A1w = A * (1.0 + prm[P_OMEGA]), Aw = -A * prm[P_OMEGA];
    const double KCr = K + Cr, KVpR = K * prm[P_VPR];
    const double VT = prm[P_VT], vmax = prm[P_VMAX], h = prm[P_DT];
    const double half = 0.5 * h, h6 = h / 6.0;
    const double a0 = alpha, ah = alpha, a1 = alpha;
    double (*R0)[RW] = w->R0, (*R1)[RW] = w->R1, (*R2)[RW] = w->R2, (*R3)[RW] = w->R3;
    int64_t bad = -1;
    for (int r = -4; r < -2; r++) {
        int o = r & 3, yy = mod(r, L);
        memcpy(&R0[o][1], &V[yy * L], L * sizeof(double));
        halo(R0[o]);
    }
    for (int i = -3; i < L + 3; i++) {
        int r = i;
        if (r <= L - 1) {  /* stage 1 on row r: only dV is needed */
            int oq = (r + 1) & 3;
            if (r + 1 == L) {
                memcpy(R0[oq], R0[WRAP], (L + 2) * sizeof(double));
            } else {
                memcpy(&R0[oq][1], &V[mod(r + 1, L) * L], L * sizeof(double));
                halo(R0[oq]);
                if (r + 1 == 0) memcpy(R0[WRAP], R0[oq], (L + 2) * sizeof(double));
            }
            int y = mod(r, L), o = r & 3, om = (r - 1) & 3;
            double *restrict aV = &w->loc[o][3][0];
            const double *restrict gy = g + y * L, *restrict py = Vp + y * L, *restrict my = mu + y * L;
            const double *restrict ny = npb + y * L;
#pragma omp simd
            for (int x = 0; x < L; x++) {
                double v = R0[o][x + 1];
                double dV = DV(v, gy[x], py[x], my[x], LAP(R0, om, o, oq, x), ny[x]);
                aV[x] = dV;
                R1[o][x + 1] = fma(half, dV, v);
            }
            halo(R1[o]);
            if (r == 0) memcpy(R1[WRAP], R1[0], (L + 2) * sizeof(double));
        }
        r = i - 1;  /* stage 2 on row i - 1 */
        if (r >= -2 && r <= L - 1) {
            int y = mod(r, L), o = r & 3, om = (r - 1) & 3;
            int oq = r == L - 1 ? WRAP : (r + 1) & 3;
            double *restrict aV = &w->loc[o][3][0];
            const double *restrict vy = V + y * L, *restrict gy = g + y * L, *restrict py = Vp + y * L;
            const double *restrict my = mu + y * L, *restrict ny = npb + y * L, *restrict cy = cb + y * L;
#pragma omp simd
            for (int x = 0; x < L; x++) {
                double V1 = vy[x], G = gy[x], P = py[x], M = my[x], c = cy[x];
                LOCAL(V1, G, P, M, c, a0, k1g, k1p, k1m)
                double G2 = fma(half, k1g, G), P2 = fma(half, k1p, P), M2 = fma(half, k1m, M);
                double v = R1[o][x + 1];
                double dV = DV(v, G2, P2, M2, LAP(R1, om, o, oq, x), ny[x]);
                aV[x] = aV[x] + 2.0 * dV;
                R2[o][x + 1] = fma(half, dV, V1);
            }
            halo(R2[o]);
            if (r == 0) memcpy(R2[WRAP], R2[0], (L + 2) * sizeof(double));
        }
        r = i - 2;  /* stage 3 on row i - 2 */
        if (r >= -1 && r <= L - 1) {
            int y = mod(r, L), o = r & 3, om = (r - 1) & 3;
            int oq = r == L - 1 ? WRAP : (r + 1) & 3;
            double *restrict aV = &w->loc[o][3][0];
            const double *restrict vy = V + y * L, *restrict gy = g + y * L, *restrict py = Vp + y * L;
            const double *restrict my = mu + y * L, *restrict ny = npb + y * L, *restrict cy = cb + y * L;
#pragma omp simd
            for (int x = 0; x < L; x++) {
                double V1 = vy[x], G = gy[x], P = py[x], M = my[x], c = cy[x];
                LOCAL(V1, G, P, M, c, a0, k1g, k1p, k1m)
                double G2 = fma(half, k1g, G), P2 = fma(half, k1p, P), M2 = fma(half, k1m, M);
                double V2 = R1[o][x + 1];
                LOCAL(V2, G2, P2, M2, c, ah, k2g, k2p, k2m)
                double G3 = fma(half, k2g, G), P3 = fma(half, k2p, P), M3 = fma(half, k2m, M);
                double v = R2[o][x + 1];
                double dV = DV(v, G3, P3, M3, LAP(R2, om, o, oq, x), ny[x]);
                aV[x] = aV[x] + 2.0 * dV;
                R3[o][x + 1] = fma(h, dV, V1);
            }
            halo(R3[o]);
            if (r == 0) memcpy(R3[WRAP], R3[0], (L + 2) * sizeof(double));
        }
        r = i - 3;  /* stage 4 and finish on row r */
        if (r < 0) continue;
        {
            int y = r, o = r & 3, om = (r - 1) & 3;
            int oq = r == L - 1 ? WRAP : (r + 1) & 3;
            const double *restrict aV = &w->loc[o][3][0];
            double *restrict vy = V + y * L, *restrict gy = g + y * L, *restrict py = Vp + y * L;
            double *restrict my = mu + y * L;
            const double *restrict ny = npb + y * L, *restrict cy = cb + y * L;
            int nb = 0;
#pragma omp simd
            for (int x = 0; x < L; x++) {
                double V1 = vy[x], G = gy[x], P = py[x], M = my[x], c = cy[x];
                LOCAL(V1, G, P, M, c, a0, k1g, k1p, k1m)
                double G2 = fma(half, k1g, G), P2 = fma(half, k1p, P), M2 = fma(half, k1m, M);
                double V2 = R1[o][x + 1];
                LOCAL(V2, G2, P2, M2, c, ah, k2g, k2p, k2m)
                double G3 = fma(half, k2g, G), P3 = fma(half, k2p, P), M3 = fma(half, k2m, M);
                double V3 = R2[o][x + 1];
                LOCAL(V3, G3, P3, M3, c, ah, k3g, k3p, k3m)
                double G4 = fma(h, k3g, G), P4 = fma(h, k3p, P), M4 = fma(h, k3m, M);
                double v = R3[o][x + 1];
                double dV = DV(v, G4, P4, M4, LAP(R3, om, o, oq, x), ny[x]);
                LOCAL(v, G4, P4, M4, c, a1, k4g, k4p, k4m)
                double vn = fma(h6, aV[x] + dV, V1);
                vy[x] = vn;
                gy[x] = fma(h6, ((k1g + 2.0 * k2g) + 2.0 * k3g) + k4g, G);
                py[x] = fma(h6, ((k1p + 2.0 * k2p) + 2.0 * k3p) + k4p, P);
                my[x] = fma(h6, ((k1m + 2.0 * k2m) + 2.0 * k3m) + k4m, M);
                nb += fabs(vn) < vmax ? 0 : 1;
            }
            if (nb > 0 && bad < 0) {
                for (int x = 0; x < L; x++)
                    if (!(fabs(vy[x]) < vmax)) { bad = (int64_t)y * L + x; break; }
            }
        }
    }
    return bad;
}

/* Advance B members by n steps on nthreads threads. Member b's arrays start at b * stride (doubles) in each of V, g,
 * Vp, mu, npb, cb; alpha[b] is its (constant) gain. One member per thread (OpenMP). Returns the
 * number of members that went bad. */
int advance(int B, int n, int64_t stride, double *V, double *g, double *Vp, double *mu,
            const double *npb, const double *cb, const double *alpha, const double *prm,
            int nthreads, int variant)
{
    int nbad = 0;
#pragma omp parallel num_threads(nthreads)
    {
        work_t *w = aligned_alloc(64, (sizeof(work_t) + 63) / 64 * 64);
        memset(w, 0, sizeof *w);
#pragma omp for schedule(static) reduction(+:nbad)
        for (int b = 0; b < B; b++) {
            int64_t off = (int64_t)b * stride;
            for (int k = 0; k < n; k++) {
                int64_t bad = variant == 1
                    ? step_rc(V + off, g + off, Vp + off, mu + off, npb + off, cb + off, w, alpha[b], prm)
                    : step(V + off, g + off, Vp + off, mu + off, npb + off, cb + off, w, alpha[b], prm);
                if (bad >= 0) {
                    nbad++;
                    break;
                }
            }
        }
        free(w);
    }
    return nbad;
}

int lattice_size(void) { return L; }
