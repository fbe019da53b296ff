/* One agent-iteration of Algorithm 1 (Stewart et al. 2011) in C, over the generated cost.
 *
 * agents/costfn.py appends this file to the C that CasADi generates for one
 * (N, H, dt, variant) and compiles both into one shared object, so the calls to
 * direction/trial/check/cost below are plain C calls, not one ctypes call each.
 * Python (agents/optimizer.py) binds one dmpc_agent per agent to its numpy
 * buffers once and calls dmpc_propose and dmpc_update per iteration.
 *
 * Every formula does the arithmetic of the Python it replaced in the same order
 * (docs/algorithm.md, "The iteration in C"), so runs are bit for bit the same.
 * DMPC_IW, DMPC_W, DMPC_ARG, DMPC_RES: work sizes, #defined by agents/costfn.py.
 */

#include <math.h>

/* CasADi's work arrays (for SX functions it keeps its intermediates in locals: sizes 0 today).
 * Thread-local, because ctypes releases the GIL: runs in threads of one process (a Dask worker
 * with several threads) may call this library at the same time. */
static _Thread_local casadi_int dmpc_iw[DMPC_IW + 1];
static _Thread_local casadi_real dmpc_w[DMPC_W + 1];

/* -- flat-pointer entry points (ctypes needs no pointer arrays per call) ------------ */

CASADI_SYMBOL_EXPORT int dmpc_cost(const double* z0, const double* u, const double* p, double* J) {
  const casadi_real* arg[DMPC_ARG] = {z0, u, p};
  casadi_real* res[DMPC_RES] = {J};
  return cost(arg, res, dmpc_iw, dmpc_w, 0);
}

CASADI_SYMBOL_EXPORT int dmpc_cost_grad(const double* z0, const double* u, const double* p,
                                        double* J, double* g) {
  const casadi_real* arg[DMPC_ARG] = {z0, u, p};
  casadi_real* res[DMPC_RES] = {J, g};
  return cost_grad(arg, res, dmpc_iw, dmpc_w, 0);
}

CASADI_SYMBOL_EXPORT int dmpc_convex(const double* z0, const double* u, const double* gamma,
                                     const double* w, const double* p, double* out) {
  const casadi_real* arg[DMPC_ARG] = {z0, u, gamma, w, p};
  casadi_real* res[DMPC_RES] = {out};
  return convex(arg, res, dmpc_iw, dmpc_w, 0);
}

/* -- the iteration --------------------------------------------------------------------- */

/* One agent's buffers and settings; mirrored by agents.costfn.AgentBuffers (same order). */
typedef struct {
  const double *z0, *p, *lo, *hi;   /* z(t), cost parameters, input box U_i */
  double *u;                        /* the agent's view u^[p] of every robot, (N, H, 2) */
  double *J, *nu, *slope, *a;       /* direction: J~, ν (N, H, 2), ∇_jJ~ᵀν_j (N); trial step sizes (N) */
  double *cand, *heard, *w0;        /* received ũ (N, H, 2), 1/0 per robot, w_j = 1/N */
  double *gamma, *costs, *blend;    /* check: γ (N, H, 2), J~(ũ_1..ũ_N), J~_new (N + 1), u + Σ w_j γ_j */
  double *w, *ranked, *trial_u;     /* elimination scratch: N, N, (N, H, 2) */
  double *own;                      /* out: the own candidate u_i^[p+1], (H, 2) */
  double alpha_bar, beta, sigma;    /* Armijo: first step, backtracking factor, sufficient decrease */
  double rounding;                  /* J~'s rounding level is rounding * sqrt(J~) at this state */
  double last_cost;                 /* out: J~ of the view after the latest call */
  double rounding_per_metre;        /* rounding = rounding_per_metre * max |z(t)| (docs/algorithm.md) */
  double initial_fraction;          /* the first step's warm start: this fraction of the upper bounds */
  long long n, h, i, max_backtracks;
  long long started;                /* a step has begun (the next one shifts the view, eq. 21) */
  /* counters: iterations, armijo_failures, unresolved, eliminations, backtracks */
  long long iterations, armijo_failures, unresolved, eliminations, backtracks;
} dmpc_agent;

/* sizeof(dmpc_agent): agents/costfn.py checks its mirror against it when it loads the library. */
CASADI_SYMBOL_EXPORT long long dmpc_agent_size(void) { return (long long)sizeof(dmpc_agent); }

/* Step t begins at the measured state z(t) (N x 3, row-major): bind it, the rounding level of J~ at
 * it, and warm-start the view (eq. 21): shifted by one step with a zero input last, or on the first
 * step that fraction of the upper bounds (u^[0](.|0) != 0 helps convergence, paper section 3.2). */
CASADI_SYMBOL_EXPORT void dmpc_start_step(dmpc_agent* s, const double* z) {
  const long long n = s->n, m = 2 * s->h;
  double* z0 = (double*)s->z0;
  double top = 0.0; /* max |z| of a finite state, as numpy's np.abs(z).max() */
  for (long long j = 0; j < 3 * n; j++) {
    z0[j] = z[j];
    if (fabs(z[j]) > top) top = fabs(z[j]);
  }
  s->rounding = s->rounding_per_metre * top;
  double* u = s->u;
  if (!s->started) {
    for (long long k = 0; k < n * m; k++) u[k] = s->initial_fraction * s->hi[k % 2];
    s->started = 1;
    return;
  }
  for (long long j = 0; j < n; j++) {
    double* row = u + j * m;
    for (long long k = 0; k + 2 < m; k++) row[k] = row[k + 2];
    row[m - 2] = row[m - 1] = 0.0;
  }
}

/* Largest α = ᾱβ^q with J~(u) − J~(u_i + αν_i) ≥ −σα∇J~ᵀν (eq. 14), else 0. The search ends
 * early once the required decrease is below J~'s rounding level: no α from there on can show
 * a decrease that is not noise. Returns < 0 if the cost could not be evaluated. */
static double dmpc_armijo(dmpc_agent* s, double j0, double slope) {
  if (slope >= 0.0) return 0.0; /* already stationary within the bounds */
  const double floor = s->rounding * sqrt(j0);
  const casadi_real* arg[DMPC_ARG] = {s->z0, s->u, s->nu, s->a, s->p};
  casadi_real* res[DMPC_RES] = {s->J};
  double alpha = s->alpha_bar;
  for (long long q = 0; q < s->max_backtracks; q++) {
    const double required = -s->sigma * alpha * slope;
    if (required < floor) {
      s->unresolved++;
      s->backtracks += q;
      return 0.0;
    }
    s->a[s->i] = alpha;
    const int failed = trial(arg, res, dmpc_iw, dmpc_w, 0);
    s->a[s->i] = 0.0;
    if (failed) return -1.0;
    if (j0 - s->J[0] >= required) {
      s->backtracks += q;
      return alpha;
    }
    alpha *= s->beta;
  }
  s->armijo_failures++;
  s->backtracks += s->max_backtracks;
  return 0.0;
}

/* J~, ν = P(u − ∇J~) − u and the slopes ∇_jJ~ᵀν_j (eq. 13) into s->J, s->nu, s->slope. */
static int dmpc_direction(dmpc_agent* s) {
  const casadi_real* arg[DMPC_ARG] = {s->z0, s->u, s->p, s->lo, s->hi};
  casadi_real* res[DMPC_RES] = {s->J, s->nu, s->slope};
  return direction(arg, res, dmpc_iw, dmpc_w, 0);
}

/* With the direction in s: the Armijo step and the own candidate (eq. 14-16); 2 if a trial failed. */
static int dmpc_candidate(dmpc_agent* s) {
  const double j0 = s->J[0];
  s->last_cost = j0;
  const double alpha = dmpc_armijo(s, j0, s->slope[s->i]);
  if (alpha < 0.0) return 2;
  s->iterations++;
  const long long m = 2 * s->h, base = s->i * m;
  const double step = alpha / (double)s->n;
  for (long long k = 0; k < m; k++) s->own[k] = s->u[base + k] + step * s->nu[base + k];
  return 0;
}

/* Own candidate u_i^[p+1] = u_i^[p] + w_i α_i ν_i with w_i = 1/N (eq. 13-16) into s->own. */
CASADI_SYMBOL_EXPORT int dmpc_propose(dmpc_agent* s) {
  if (dmpc_direction(s)) return 1;
  return dmpc_candidate(s);
}

/* numpy's argmax: the first largest entry, or the first NaN. */
static long long dmpc_argmax(const double* x, long long n) {
  long long best = 0;
  double top = x[0];
  if (isnan(top)) return 0;
  for (long long j = 1; j < n; j++) {
    if (!(x[j] <= top)) {
      top = x[j];
      best = j;
      if (isnan(top)) break;
    }
  }
  return best;
}

static double dmpc_dot(const double* x, const double* y, long long n) {
  double sum = 0.0;
  for (long long j = 0; j < n; j++) sum += x[j] * y[j];
  return sum;
}

/* Remove the worst directions until J~(u + Σ w_j γ_j) ≤ Σ w_j J~(ũ_j) (eq. 19-20); s->w holds
 * the weights left. With one direction k left, u + γ_k is ũ_k and its cost J~(ũ_k) is known. */
static int dmpc_eliminate(dmpc_agent* s, const double* j_single, double* j_new) {
  const long long n = s->n, m = 2 * s->h;
  double *w = s->w, *ranked = s->ranked;
  for (long long j = 0; j < n; j++) w[j] = s->w0[j], ranked[j] = j_single[j];
  const casadi_real* arg[DMPC_ARG] = {s->z0, s->trial_u, s->p};
  casadi_real* res[DMPC_RES] = {s->J};
  for (long long left = n - 1; left > 0; left--) {
    const long long worst = dmpc_argmax(ranked, n);
    ranked[worst] = -INFINITY;
    w[worst] = 0.0;
    double total = 0.0;
    for (long long j = 0; j < n; j++) total += w[j];
    for (long long j = 0; j < n; j++) w[j] /= total;
    s->eliminations++;
    if (left == 1) {
      *j_new = j_single[dmpc_argmax(w, n)];
      return 0;
    }
    for (long long j = 0; j < n; j++)
      for (long long k = 0; k < m; k++) s->trial_u[j * m + k] = s->u[j * m + k] + w[j] * s->gamma[j * m + k];
    if (cost(arg, res, dmpc_iw, dmpc_w, 0)) return 1;
    *j_new = s->J[0];
    if (*j_new <= dmpc_dot(w, j_single, n)) break;
  }
  return 0;
}

/* The convex-like check (eq. 17-20) on the received candidates in s->cand / s->heard: the view
 * becomes u + Σ w_j γ_j, with the worst directions eliminated first if the check fails. */
CASADI_SYMBOL_EXPORT int dmpc_update(dmpc_agent* s) {
  const casadi_real* arg[DMPC_ARG] = {s->z0, s->u, s->cand, s->heard, s->w0, s->p, s->lo, s->hi};
  casadi_real* res[DMPC_RES] = {s->gamma, s->costs, s->blend};
  if (check(arg, res, dmpc_iw, dmpc_w, 0)) return 1;
  const long long n = s->n, m = 2 * s->h;
  double j_new = s->costs[n]; /* s->costs[j < n]: J~(ũ_j), only robot j takes its full step */
  if (j_new > dmpc_dot(s->w0, s->costs, n)) {
    if (dmpc_eliminate(s, s->costs, &j_new)) return 1;
    for (long long j = 0; j < n; j++)
      for (long long k = 0; k < m; k++) s->u[j * m + k] += s->w[j] * s->gamma[j * m + k];
  } else {
    for (long long k = 0; k < n * m; k++) s->u[k] = s->blend[k];
  }
  s->last_cost = j_new;
  return 0;
}

/* -- the lossless lock-step loop --------------------------------------------------------- */

/* One time step of the N agents a[0..n-1] of one formation at the state z (dmpc_start_step), then
 * their p̄ iterations, exchanging their candidates exactly:
 * an ideal network and a codec whose round trip is the identity (cosim/engines/lossless.py). Every
 * agent proposes (eq. 13-16); each own candidate must pass the receivers' gate, [glo, ghi] per
 * entry (agents/gate.py: the box widened by its slack), else 3 is returned. All N agents hold the
 * same view at the same state, so their descent directions (eq. 13) are one computation on the same
 * numbers, and so are their convex-like checks (eq. 17-20) on the same candidates: a[0] does each,
 * the others take its result; each agent runs its own Armijo search (eq. 14) on its own block.
 * Returns 0, 1 or 2 as the direction or a trial fails, 3 as above, 11 if the check fails. */
CASADI_SYMBOL_EXPORT int dmpc_lossless_step(dmpc_agent* const* a, long long n, const double* z,
                                            long long iterations, const double* glo, const double* ghi) {
  dmpc_agent* d = a[0];
  const long long m = 2 * d->h, size = n * m;
  for (long long i = 0; i < n; i++) dmpc_start_step(a[i], z);
  for (long long p = 0; p < iterations; p++) {
    if (dmpc_direction(d)) return 1;
    for (long long i = 1; i < n; i++) {
      a[i]->J[0] = d->J[0];
      for (long long k = 0; k < size; k++) a[i]->nu[k] = d->nu[k];
      for (long long j = 0; j < n; j++) a[i]->slope[j] = d->slope[j];
    }
    for (long long i = 0; i < n; i++) {
      const int rc = dmpc_candidate(a[i]);
      if (rc) return rc;
      const double* own = a[i]->own;
      for (long long k = 0; k < m; k++) {
        if (!(own[k] >= glo[k] && own[k] <= ghi[k])) return 3; /* NaN fails both */
        d->cand[i * m + k] = own[k];
      }
      d->heard[i] = 1.0;
    }
    const long long before = d->eliminations;
    if (dmpc_update(d)) return 11;
    for (long long i = 1; i < n; i++) {
      for (long long k = 0; k < size; k++) a[i]->u[k] = d->u[k];
      a[i]->last_cost = d->last_cost;
      a[i]->eliminations += d->eliminations - before;
    }
  }
  return 0;
}

/* The same loop with a codec that is not exact: every agent holds a view of its own, so each runs
 * its own check. dmpc_propose_all: every agent's proposal of one iteration (codes as dmpc_propose).
 * dmpc_check_all: every agent's convex-like check on dec (N x H x 2: robot j's candidate as its peers
 * decoded it), each agent taking its own candidate as computed; 11 if a check fails. */
CASADI_SYMBOL_EXPORT int dmpc_propose_all(dmpc_agent* const* a, long long n) {
  for (long long i = 0; i < n; i++) {
    const int rc = dmpc_propose(a[i]);
    if (rc) return rc;
  }
  return 0;
}

CASADI_SYMBOL_EXPORT int dmpc_check_all(dmpc_agent* const* a, long long n, const double* dec) {
  const long long m = 2 * a[0]->h;
  for (long long i = 0; i < n; i++) {
    dmpc_agent* s = a[i];
    for (long long j = 0; j < n; j++) {
      const double* src = j == i ? s->own : dec + j * m;
      for (long long k = 0; k < m; k++) s->cand[j * m + k] = src[k];
      s->heard[j] = 1.0;
    }
    if (dmpc_update(s)) return 11;
  }
  return 0;
}
