/* The model step of benchmarks/baseline_loop.py (the paper rule, all N-1 others per UAV) in plain C.

   Built by benchmarks/cstep.py with the system compiler (cc -O2 -ffp-contract=off -fPIC -shared) and
   called through ctypes; it exists only to be timed beside the compiled engine. Same loops, same
   operand order as the Python loop; the paper rule only. Units: m, m/s, s. */

#include <math.h>
#include <stdint.h>
#include <stdlib.h>

#define EPS 1e-9

typedef struct {
    double x, y, z;
} vec;

/* scalars, in this order (benchmarks/cstep.py SCALARS) */
enum {
    P_D_SAFE1, P_D_SAFE2, P_D_SEP, P_R_MIN, P_V_TOR, P_R0_TOR, P_A_TOR, P_K_TOR, P_C_TOR, P_TAU_H,
    P_D0, P_M_ON, P_M_OFF, P_K_CPA, P_K, P_W1, P_W2, P_W3, P_W4, P_DT, P_V0, P_A_MAX, P_KAPPA,
    P_THETA_MAX, P_PITCH_MIN, P_PITCH_MAX, P_GOAL_RADIUS, P_SIN_MIN, P_OVERTAKE_MISS_MIN, P_COUNT
};
/* flags, in this order (benchmarks/cstep.py FLAGS) */
enum { F_ALIGN_PLAIN, F_H_ONLY, F_EQ32_LITERAL, F_EXCLUSIVE, F_TARGET_UNIT, F_INTER_SEP_NET, F_COUNT };

static vec v3(double x, double y, double z) { vec r = {x, y, z}; return r; }
static vec sub(vec a, vec b) { return v3(a.x - b.x, a.y - b.y, a.z - b.z); }
static vec add(vec a, vec b) { return v3(a.x + b.x, a.y + b.y, a.z + b.z); }
static vec scale(double s, vec a) { return v3(s * a.x, s * a.y, s * a.z); }
static double dot(vec a, vec b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
static double norm(vec a) { return sqrt(a.x * a.x + a.y * a.y + a.z * a.z); }
static vec cross(vec a, vec b) {
    return v3(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}
static vec unit(vec a) {
    double n = norm(a);
    return n < EPS ? v3(0.0, 0.0, 0.0) : v3(a.x / n, a.y / n, a.z / n);
}
static vec starboard(vec v) {
    vec side = v3(v.y, -v.x, 0.0);
    return norm(side) < 1e-6 * norm(v) ? v3(0.0, -1.0, 0.0) : unit(side);
}
static double psi(double r, double reach, double r_min) {
    return r <= reach ? 1.0 / sqrt(fmax(r, r_min)) - 1.0 / sqrt(reach) : 0.0;
}
static double braking(double r, double a, double p) {
    if (r <= 0.0) return 0.0;
    return r * p < a / p ? r * p : sqrt(fmax(2.0 * a * r - a * a / (p * p), 0.0));
}
static vec load(const double *a, int64_t i) { return v3(a[3 * i], a[3 * i + 1], a[3 * i + 2]); }
static void store(double *a, int64_t i, vec v) { a[3 * i] = v.x; a[3 * i + 1] = v.y; a[3 * i + 2] = v.z; }

static vec cpa_direction(vec rel, vec vi, vec vj, vec miss, int64_t si, int64_t sj, const double *p,
                         const int64_t *f) {
    vec h = cross(vi, vj);
    double hn = norm(h);
    vec h_hat = hn > 0 ? scale(1.0 / hn, h) : h;
    vec crossing = scale(dot(h, rel) >= 0.0 ? -1.0 : 1.0, h_hat);
    if (f[F_H_ONLY]) return crossing;
    double speeds = norm(vi) * norm(vj);
    double sin_a = speeds > 0 ? hn / speeds : 0.0;
    if (sin_a >= p[P_SIN_MIN]) return crossing;
    vec right = starboard(vi);
    if (dot(vi, vj) < 0.0) return right;
    vec vi_hat = unit(vi);
    vec m_perp = sub(miss, scale(dot(miss, vi_hat), vi_hat));
    if (norm(m_perp) > p[P_OVERTAKE_MISS_MIN]) return scale(-1.0, unit(m_perp));
    return scale(si < sj ? 1.0 : -1.0, right);
}

static vec turn_limited(vec u_old, vec u_des, double kappa, double theta_max) {
    double c = fmin(fmax(dot(u_old, u_des), -1.0), 1.0);
    double alpha = acos(c);
    double beta = fmin(kappa * alpha, theta_max);
    if (!(beta < alpha)) return u_des;
    vec normal = sub(u_des, scale(c, u_old));
    normal = norm(normal) <= EPS ? starboard(u_old) : unit(normal);
    return add(scale(cos(beta), u_old), scale(sin(beta), normal));
}

static vec pitch_clamped(vec u, vec u_old, const double *p) {
    if (sin(p[P_PITCH_MIN]) <= u.z && u.z <= sin(p[P_PITCH_MAX])) return u;
    vec h = unit(v3(u.x, u.y, 0.0));
    if (norm(h) == 0) h = unit(v3(u_old.x, u_old.y, 0.0));
    if (norm(h) == 0) h = v3(1.0, 0.0, 0.0);
    double g = u.z > sin(p[P_PITCH_MAX]) ? p[P_PITCH_MAX] : p[P_PITCH_MIN];
    return v3(cos(g) * h.x, cos(g) * h.y, sin(g));
}

static vec constrain(vec v_old, vec v_des, int fixed_wing, const double *p) {
    double kappa = p[P_KAPPA];
    vec u_old = unit(v_old);
    if (fixed_wing) {
        vec u_des = norm(v_des) < EPS ? u_old : unit(v_des);
        return scale(p[P_V0], pitch_clamped(turn_limited(u_old, u_des, kappa, p[P_THETA_MAX]), u_old, p));
    }
    vec vd = scale(fmin(1.0, p[P_V0] / fmax(norm(v_des), EPS)), v_des);
    vec delta = scale(kappa, sub(vd, v_old));
    double dn = norm(delta);
    double cap = p[P_A_MAX] * p[P_DT];
    if (dn > cap) delta = scale(cap / dn, delta);
    vec v = add(v_old, delta);
    double speed = norm(v);
    if (!(norm(v_old) > EPS && speed > EPS)) return v;
    vec u = pitch_clamped(turn_limited(u_old, unit(v), 1.0, p[P_THETA_MAX]), u_old, p);
    return scale(speed, u);
}

static int is_latched(const int64_t *keys, int64_t count, int64_t key) {
    int64_t lo = 0, hi = count;
    while (lo < hi) {
        int64_t mid = lo + (hi - lo) / 2;
        if (keys[mid] < key) lo = mid + 1;
        else hi = mid;
    }
    return lo < count && keys[lo] == key;
}

/* One step of every active UAV. `active` lists the active indices ascending (count *n_active, updated
   when swarms arrive); `latch` holds the sorted keys i*n+j of the latched pairs (count *n_latch,
   capacity `latch_cap`), replaced by this step's; `latch_tmp` is scratch of the same capacity,
   `new_vel` scratch of 3n, `sums` scratch of 4*(max swarm code + 1). Returns 0, or -1 if the
   latches overflow their capacity. */
static int step(int64_t n, double *pos, double *vel, const int64_t *swarm, const double *goal,
                const int64_t *fixed_wing, int64_t *active, int64_t *n_active, int64_t *latch,
                int64_t *n_latch, int64_t latch_cap, int64_t *latch_tmp, double *new_vel, double *sums,
                int64_t n_swarms, const double *p, const int64_t *f) {
    int64_t na = *n_active, nl = 0;
    for (int64_t a = 0; a < na; a++) {
        int64_t i = active[a];
        vec pi = load(pos, i), vi = load(vel, i);
        int64_t si = swarm[i];
        vec sep = v3(0, 0, 0), ali = sep, cen = sep, cpa = sep;
        int64_t n_rep = 0, n_flock = 0, n_cpa = 0;
        for (int64_t b = 0; b < na; b++) {
            int64_t j = active[b];
            if (j == i) continue;
            vec rel = sub(load(pos, j), pi);
            double r = norm(rel);
            int repulse = 0;
            if (swarm[j] == si) {
                if (r < p[P_D_SAFE1]) {
                    vec v_rel = sub(load(vel, j), vi);
                    vec a_ij;
                    if (f[F_ALIGN_PLAIN]) {
                        a_ij = v_rel;
                    } else {
                        double speed_rel = norm(v_rel);
                        double allowed = fmax(p[P_V_TOR], braking(r - p[P_R0_TOR], p[P_A_TOR], p[P_K_TOR]));
                        double excess = speed_rel - allowed;
                        double gain = excess > 0.0 && speed_rel > 0 ? p[P_C_TOR] * excess / speed_rel : 0.0;
                        a_ij = scale(gain, v_rel);
                    }
                    ali = add(ali, a_ij);
                    cen = add(cen, rel);
                    n_flock++;
                    repulse = r < p[P_D_SEP];
                }
            } else if (r < p[P_D_SAFE2]) {
                vec vj = load(vel, j);
                vec v_rel = sub(vj, vi);
                double vv = dot(v_rel, v_rel);
                int moving = vv >= 1e-12;
                double tau = moving ? -dot(rel, v_rel) / vv : INFINITY;
                vec miss = add(rel, scale(moving ? tau : 0.0, v_rel));
                double thr = p[P_D0] + (is_latched(latch, *n_latch, i * n + j) ? p[P_M_OFF] : p[P_M_ON]);
                if (moving && 0.0 < tau && tau <= p[P_TAU_H] && norm(miss) < thr) {
                    if (nl >= latch_cap) return -1;
                    latch_tmp[nl++] = i * n + j; /* i ascending, then j ascending: sorted */
                    vec e = cpa_direction(rel, vi, vj, miss, si, swarm[j], p, f);
                    double mag = p[P_K_CPA] * psi(r, p[P_D_SAFE2], p[P_R_MIN]);
                    if (f[F_EQ32_LITERAL]) {
                        vec h = cross(vi, vj);
                        double hn = norm(h);
                        double sin_a = hn / fmax(norm(vi) * norm(vj), EPS);
                        mag = mag * sin_a * (fabs(dot(h, rel)) / fmax(hn, EPS)) / fmax(r, p[P_R_MIN]);
                    }
                    cpa = add(cpa, scale(mag, e));
                    n_cpa++;
                } else {
                    repulse = f[F_INTER_SEP_NET] && r < p[P_D0];
                }
            }
            if (repulse) {
                vec away = scale(-1.0 / fmax(r, p[P_R_MIN]), rel);
                sep = add(sep, scale(p[P_K] * psi(r, p[P_D_SEP], p[P_R_MIN]), away));
                n_rep++;
            }
        }
        sep = scale(1.0 / (double)(n_rep > 1 ? n_rep : 1), sep);
        ali = scale(1.0 / (double)(n_flock > 1 ? n_flock : 1), ali);
        cen = scale(1.0 / (double)(n_flock > 1 ? n_flock : 1), cen);
        cpa = scale(1.0 / (double)(n_cpa > 1 ? n_cpa : 1), cpa);
        vec to_goal = sub(load(goal, i), pi);
        vec tar = f[F_TARGET_UNIT] ? unit(to_goal) : to_goal;
        vec repulsion = add(sep, cpa);
        vec v_des;
        if (f[F_EXCLUSIVE] && n_cpa > 0) {
            v_des = add(vi, scale(p[P_W1], repulsion));
        } else {
            v_des = add(add(scale(p[P_W1], repulsion), scale(p[P_W2], ali)),
                        add(scale(p[P_W3], cen), scale(p[P_W4], tar)));
        }
        store(new_vel, i, constrain(vi, v_des, (int)fixed_wing[i], p));
    }
    for (int64_t a = 0; a < na; a++) {
        int64_t i = active[a];
        vec v = load(new_vel, i);
        store(vel, i, v);
        store(pos, i, add(load(pos, i), scale(p[P_DT], v)));
    }
    for (int64_t k = 0; k < nl; k++) latch[k] = latch_tmp[k];
    *n_latch = nl;
    /* arrival: a swarm whose centroid of active UAVs is within goal_radius of its goal leaves */
    for (int64_t s = 0; s < 4 * n_swarms; s++) sums[s] = 0.0;
    for (int64_t a = 0; a < na; a++) {
        int64_t i = active[a], s = swarm[i];
        sums[4 * s] += pos[3 * i];
        sums[4 * s + 1] += pos[3 * i + 1];
        sums[4 * s + 2] += pos[3 * i + 2];
        sums[4 * s + 3] += 1.0;
    }
    int64_t kept = 0;
    for (int64_t a = 0; a < na; a++) {
        int64_t i = active[a], s = swarm[i];
        double c = sums[4 * s + 3];
        vec centroid = v3(sums[4 * s] / c, sums[4 * s + 1] / c, sums[4 * s + 2] / c);
        if (!(norm(sub(centroid, load(goal, i))) < p[P_GOAL_RADIUS])) active[kept++] = i;
    }
    if (kept != na) { /* drop the latches of departed UAVs */
        int64_t m = 0;
        for (int64_t k = 0; k < nl; k++) {
            int64_t ki = latch[k] / n, kj = latch[k] % n;
            int in_i = 0, in_j = 0;
            for (int64_t a = 0; a < kept; a++) {
                in_i |= active[a] == ki;
                in_j |= active[a] == kj;
            }
            if (in_i && in_j) latch[m++] = latch[k];
        }
        *n_latch = m;
    }
    *n_active = kept;
    return 0;
}

/* `steps` steps (stops early when every UAV has arrived); returns the steps flown, or -1 on a latch
   overflow. */
int64_t zs_run_steps(int64_t steps, int64_t n, double *pos, double *vel, const int64_t *swarm,
                     const double *goal, const int64_t *fixed_wing, int64_t *active, int64_t *n_active,
                     int64_t *latch, int64_t *n_latch, int64_t latch_cap, int64_t n_swarms, const double *p,
                     const int64_t *f) {
    int64_t *latch_tmp = malloc(sizeof(int64_t) * (size_t)(latch_cap > 0 ? latch_cap : 1));
    double *new_vel = malloc(sizeof(double) * (size_t)(3 * n));
    double *sums = malloc(sizeof(double) * (size_t)(4 * n_swarms));
    int64_t done = 0;
    if (latch_tmp && new_vel && sums) {
        for (; done < steps && *n_active > 0; done++) {
            if (step(n, pos, vel, swarm, goal, fixed_wing, active, n_active, latch, n_latch, latch_cap,
                     latch_tmp, new_vel, sums, n_swarms, p, f) != 0) {
                done = -1;
                break;
            }
        }
    } else {
        done = -1;
    }
    free(latch_tmp);
    free(new_vel);
    free(sums);
    return done;
}
